import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silpose.kernels.nearest import nearest_points, nearest_points_batch


def _brute(points, queries):
    """The lowest index among the nearest points, by the full distance matrix."""
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    return np.argmin(d2, axis=1), np.sqrt(d2.min(1))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 300), m=st.integers(0, 200), cell=st.sampled_from([0.5, 2.0, 4.0, 50.0]),
       spread=st.sampled_from([1.0, 30.0, 300.0]), seed=st.integers(0, 10_000))
def test_matches_brute_force(n, m, cell, spread, seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 2)) * spread
    queries = rng.normal(size=(m, 2)) * spread * 1.5            # inside and outside the points' box
    index, distance = nearest_points(points, queries, cell=cell)
    ref_index, ref_distance = _brute(points, queries)
    np.testing.assert_allclose(distance, ref_distance, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(index, ref_index)


def test_ties_go_to_the_lowest_index_and_integer_grids_work():
    points = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    queries = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 5.0], [-7.0, -3.0]])
    index, distance = nearest_points(points, queries, cell=1.0)
    assert index.tolist() == [0, 0, 3, 0]                      # (1, 0): 0, 1 and 2 at 1, and 3 at 1 too
    np.testing.assert_allclose(distance, [1.0, 0.0, 4.0, np.hypot(7, 3)])
    px = np.stack(np.meshgrid(np.arange(20.0), np.arange(10.0)), -1).reshape(-1, 2)
    index, distance = nearest_points(px + 0.25, px, cell=4.0)
    assert (index == np.arange(len(px))).all() and np.allclose(distance, np.hypot(0.25, 0.25))


def test_bad_input():
    with pytest.raises(ValueError, match="empty"):
        nearest_points(np.zeros((0, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="queries must have shape"):
        nearest_points(np.zeros((2, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        nearest_points(np.array([[0.0, np.nan]]), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="cell"):
        nearest_points(np.zeros((2, 2)), np.zeros((1, 2)), cell=0)
    index, distance = nearest_points(np.zeros((2, 2)), np.zeros((0, 2)))
    assert index.shape == distance.shape == (0,)


def test_a_far_flung_point_widens_the_cells_instead_of_the_grid():
    rng = np.random.default_rng(2)
    points = np.vstack([rng.uniform(0, 300, (2000, 2)), [[1e9, -1e9]]])   # one node projected from near the camera
    queries = rng.uniform(-20, 320, (500, 2))
    index, distance = nearest_points(points, queries)
    ref_index, ref_distance = _brute(points, queries)
    np.testing.assert_array_equal(index, ref_index)
    np.testing.assert_allclose(distance, ref_distance, rtol=1e-12)


def test_a_batch_answers_each_set_as_alone():
    rng = np.random.default_rng(3)
    spreads = [1.0, 40.0, 300.0, 5.0]
    points = [rng.normal(size=(n, 2)) * sp + 100 * b for b, (n, sp) in enumerate(zip([50, 1, 400, 30], spreads))]
    queries = [rng.normal(size=(m, 2)) * sp * 1.5 + 100 * b for b, (m, sp) in enumerate(zip([70, 9, 0, 200], spreads))]
    batch = nearest_points_batch(points, queries)
    assert len(batch) == 4
    for (index, distance), p, q in zip(batch, points, queries):
        alone = nearest_points(p, q)
        np.testing.assert_array_equal(index, alone[0])
        np.testing.assert_array_equal(distance, alone[1])
        ref_index, _ = _brute(p, q)
        np.testing.assert_array_equal(index, ref_index)     # its own points' rows, not the batch's
    with pytest.raises(ValueError, match="2 point sets but 1 query"):
        nearest_points_batch(points[:2], queries[:1])
