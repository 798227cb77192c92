"""Fast marching against the exact Euclidean transform and brute force."""

import numpy as np
import pytest
import scipy.ndimage as ndi
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from silpose.kernels import collapse, distance_transform, inward_distance, march
from silpose.data import noisy, person_mask

MEAN_TOL, MAX_TOL = 0.30, 1.0  # the accuracy targets, px


def check_against_edt(mask):
    d = distance_transform(mask)
    exact = ndi.distance_transform_edt(~mask)
    err = np.abs(d.astype(np.float64) - exact)
    assert d.dtype == np.float32 and d.shape == mask.shape
    assert (d >= 0).all()
    assert (d[mask] == 0).all()
    assert err.mean() <= MEAN_TOL and err.max() <= MAX_TOL, (err.mean(), err.max())
    return d


def lipschitz_excess(d):
    """Largest amount by which neighbouring values differ by more than their distance."""
    return max(np.abs(np.diff(d, axis=0)).max(initial=0), np.abs(np.diff(d, axis=1)).max(initial=0)) - 1


def brute(seeds, values):
    """min_s v(s) + |p - s| by broadcasting (small images only)."""
    si, sj = np.nonzero(seeds)
    ii, jj = np.indices(seeds.shape)
    cand = values[si, sj] + np.hypot(ii[..., None] - si, jj[..., None] - sj)
    return cand.min(axis=-1)


@pytest.fixture(scope="module")
def person():
    return person_mask(240, 320)


def test_person_mask_matches_edt(person):
    d = check_against_edt(person)
    assert lipschitz_excess(d) <= 0.05


def test_noisy_mask_matches_edt(person):
    check_against_edt(noisy(person, seed=3))


@pytest.mark.parametrize("where", [(0, 0), (17, 33), (39, 59)])
def test_single_pixel_is_exact_radial_distance(where):
    mask = np.zeros((40, 60), bool)
    mask[where] = True
    d = check_against_edt(mask)
    ii, jj = np.indices(mask.shape)
    np.testing.assert_allclose(d, np.hypot(ii - where[0], jj - where[1]), atol=1e-4)


@given(arrays(np.bool_, st.tuples(st.integers(1, 40), st.integers(1, 40)),
              elements=st.booleans()).filter(lambda m: m.any()))
def test_random_masks_match_edt(mask):
    d = check_against_edt(mask)
    assert lipschitz_excess(d) <= 0.05


@given(st.integers(0, 2**31 - 1), st.floats(0.001, 0.05))
def test_sparse_random_seeds_match_edt(seed, density):
    rng = np.random.default_rng(seed)
    mask = rng.random((48, 64)) < density
    mask[rng.integers(48), rng.integers(64)] = True
    check_against_edt(mask)


def test_inward_distance_is_distance_to_background(person):
    d1 = inward_distance(person)
    np.testing.assert_allclose(d1, ndi.distance_transform_edt(person), atol=MAX_TOL)
    assert (d1[~person] == 0).all() and (d1[person] >= 1).all()


def test_seeds_with_values_match_brute_force(rng):
    seeds = rng.random((30, 40)) < 0.02
    seeds[5, 5] = True
    values = (-10 * rng.random(seeds.shape)).astype(np.float32)
    r = march(seeds, values)
    want = brute(seeds, values)
    assert np.abs(r.distance - want).max() <= MAX_TOL
    assert np.abs(r.distance - want).mean() <= MEAN_TOL
    # every value is the exact arrival from the seed it reports
    ii, jj = np.indices(seeds.shape)
    si, sj = np.divmod(r.nearest, seeds.shape[1])
    assert seeds[si, sj].all()
    np.testing.assert_allclose(r.distance, values[si, sj] + np.hypot(ii - si, jj - sj), atol=1e-4)


def test_stop_value_ends_the_march(rng):
    seeds = np.zeros((50, 50), bool)
    seeds[[10, 35], [12, 30]] = True
    values = np.zeros(seeds.shape, np.float32)
    values[10, 12], values[35, 30] = -8.0, -5.0
    r = march(seeds, values, stop=0.0)
    want = brute(seeds, values)
    assert np.isinf(r.distance[want > 0.5]).all()
    assert (r.nearest[np.isinf(r.distance)] == -1).all()
    inside = want <= -0.5
    assert np.isfinite(r.distance[inside]).all()
    np.testing.assert_allclose(r.distance[inside], want[inside], atol=MAX_TOL)
    # union of the two disks of radius 8 and 5
    assert abs((r.distance < 0).sum() - (want < 0).sum()) <= 4


def test_labels_travel_with_the_front(rng):
    seeds = np.zeros((40, 40), bool)
    seeds[5, 5] = seeds[34, 34] = True
    labels = np.zeros(seeds.shape, np.int32)
    labels[5, 5], labels[34, 34] = 7, 9
    got = march(seeds).carry(labels, fill=-1)
    ii, jj = np.indices(seeds.shape)
    closer_to_first = np.hypot(ii - 5, jj - 5) < np.hypot(ii - 34, jj - 34) - 1
    closer_to_second = np.hypot(ii - 34, jj - 34) < np.hypot(ii - 5, jj - 5) - 1
    assert (got[closer_to_first] == 7).all() and (got[closer_to_second] == 9).all()


def test_carry_marks_unreached_pixels():
    seeds = np.zeros((20, 20), bool)
    seeds[0, 0] = True
    r = march(seeds, stop=3.0)
    got = r.carry(np.full(seeds.shape, 5.0), fill=np.nan)
    assert np.isnan(got[np.isinf(r.distance)]).all() and (got[np.isfinite(r.distance)] == 5).all()
    with pytest.raises(ValueError, match="shape"):
        r.carry(np.zeros((3, 3)))


def test_max_distance_ends_early(person):
    full = distance_transform(person)
    near = distance_transform(person, max_distance=10.0)
    finite = np.isfinite(near)
    assert (near[finite] <= 10.0).all() and np.isinf(near[full > 10.5]).all()
    assert finite[full <= 9.5].all()
    np.testing.assert_array_equal(near[finite], full[finite])


def test_empty_mask_is_inf_and_full_mask_is_zero():
    assert np.isinf(distance_transform(np.zeros((7, 9), bool))).all()
    np.testing.assert_array_equal(distance_transform(np.ones((7, 9), bool)), 0)
    assert np.isinf(inward_distance(np.ones((7, 9), bool))).all()


@pytest.mark.parametrize("bad, match", [
    (np.zeros((5, 5), np.uint8), "bool"),
    ([[True, False]], "bool"),
    (np.zeros(5, bool), "2-D"),
    (np.zeros((2, 3, 4), bool), "2-D"),
    (np.zeros((0, 4), bool), "2-D"),
])
def test_bad_masks_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        distance_transform(bad)


def test_bad_march_arguments_raise():
    seeds = np.ones((3, 3), bool)
    with pytest.raises(ValueError, match="finite"):
        march(seeds, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="bucket"):
        march(seeds, bucket=0)
    with pytest.raises(ValueError, match="stop"):
        march(seeds, stop=float("nan"))


def test_collapse_measures_boundary_between_feet_with_wrap_around():
    H, W = 9, 20
    seeds = np.zeros((H, W), bool)
    seeds[0] = seeds[-1] = True
    u = np.zeros((H, W))
    u[0] = (np.arange(W) + 15) % 20  # contour 0 closes between columns 4 and 5
    u[-1] = np.arange(W)
    contour = np.full((H, W), -1)
    contour[0], contour[-1] = 0, 1
    imp = collapse(march(seeds), u, contour, [20.0, 50.0], ~seeds)
    np.testing.assert_allclose(imp[1], 1.0)  # feet one step apart, also across the wrap
    assert (imp[3:6] == 70.0).any(axis=0).all()  # fronts from different contours meet
    assert (imp[seeds] == 0).all()
