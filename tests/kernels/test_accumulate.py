import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from silpose.kernels.accumulate import accumulate, gauss_newton, wrench_blocks


def inputs(n, p, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 2, p)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2, 2)),
            rng.uniform(0.1, 2.0, n))


@given(n=st.sampled_from([0, 1, 2, 3, 63, 64, 65, 200]), p=st.integers(1, 12),
       weighted=st.booleans(), seed=st.integers(0, 1000))
def test_accumulate_matches_einsum(n, p, weighted, seed):
    J, v, M, w = inputs(n, p, seed)
    g, H = accumulate(J, v, M, w if weighted else None)
    w = w if weighted else np.ones(n)
    assert g.shape == (p,) and H.shape == (p, p) and g.dtype == H.dtype == np.float64
    np.testing.assert_allclose(g, np.einsum("n,nkp,nk->p", w, J, v), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(H, np.einsum("n,nkp,nkl,nlq->pq", w, J, M, J), rtol=1e-12, atol=1e-12)


@given(n=st.sampled_from([0, 1, 5, 64, 130]), p=st.integers(1, 10), seed=st.integers(0, 1000))
def test_gauss_newton_matches_einsum(n, p, seed):
    rng = np.random.default_rng(seed)
    J, r, w = rng.normal(size=(n, p)), rng.normal(size=n), rng.uniform(size=n)
    g, H = gauss_newton(J, r, w)
    np.testing.assert_allclose(g, np.einsum("n,n,np->p", w, r, J), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(H, np.einsum("n,np,nq->pq", w, J, J), rtol=1e-12, atol=1e-12)
    g1, H1 = gauss_newton(J, r)
    np.testing.assert_allclose(H1, J.T @ J, rtol=1e-12, atol=1e-12)


def test_zero_points_give_zeros():
    g, H = accumulate(np.zeros((0, 2, 4)), np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert (g == 0).all() and (H == 0).all() and H.shape == (4, 4)


def test_deterministic_large():
    J, v, M, w = inputs(10_000, 32, seed=7)
    g0, H0 = accumulate(J, v, M, w)
    for _ in range(3):
        g, H = accumulate(J, v, M, w)
        np.testing.assert_array_equal(g, g0)
        np.testing.assert_array_equal(H, H0)
    ref = np.einsum("n,nkp,nkl,nlq->pq", w, J, M, J, optimize=True)
    assert np.abs(H0 - ref).max() <= 1e-9 * np.abs(ref).max()


@pytest.mark.parametrize("args, match", [
    ((np.zeros((3, 3, 4)), np.zeros((3, 2)), np.zeros((3, 2, 2))), "J must have shape"),
    ((np.zeros((3, 2, 4)), np.zeros((2, 2)), np.zeros((3, 2, 2))), "v must have shape"),
    ((np.zeros((3, 2, 4)), np.zeros((3, 2)), np.zeros((3, 2, 3))), "M must have shape"),
    ((np.zeros((3, 2, 4)), np.zeros((3, 2)), np.zeros((3, 2, 2)), np.zeros(4)), "w must have shape"),
    ((np.full((3, 2, 4), np.nan), np.zeros((3, 2)), np.zeros((3, 2, 2))), "J contains NaN"),
    ((np.zeros((3, 2, 4)), np.zeros((3, 2), complex), np.zeros((3, 2, 2))), "real numbers"),
])
def test_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        accumulate(*args)


def test_gauss_newton_bad_input():
    with pytest.raises(ValueError, match="r must have shape"):
        gauss_newton(np.zeros((3, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="J must have shape"):
        gauss_newton(np.zeros((3, 2, 1)), np.zeros(3))


@pytest.mark.parametrize("p", [1, 3, 4, 8, 34])
def test_symmetric_m_fast_path(p):
    # symmetric M takes the upper-triangle path; must equal the general sum
    J, v, M, w = inputs(301, p, seed=p)
    M = M + M.transpose(0, 2, 1)
    g, H = accumulate(J, v, M, w)
    np.testing.assert_allclose(H, np.einsum("n,nkp,nkl,nlq->pq", w, J, M, J), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g, np.einsum("n,nkp,nk->p", w, J, v), rtol=1e-12, atol=1e-12)
    assert (H == H.T).all()


@pytest.mark.parametrize("which", range(4))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_single_non_finite_entry_detected(which, bad):
    args = list(inputs(100, 5, seed=1))
    for m in (args[2], args[2].transpose(0, 2, 1)):       # general and symmetric M
        a = [x.copy() for x in args[:2]] + [m.copy() if which != 2 else (m + m.transpose(0, 2, 1)),
                                            args[3].copy()]
        a[which].flat[a[which].size // 2] = bad
        with pytest.raises(ValueError, match=f"{'JvMw'[which]} contains NaN"):
            accumulate(*a)
    with pytest.raises(ValueError, match="r contains NaN"):
        gauss_newton(np.ones((4, 3)), np.array([0, bad, 0, 0]))
    # and a good call afterwards is unaffected by the reused work buffers
    g, H = accumulate(*args)
    np.testing.assert_allclose(H, np.einsum("n,nkp,nkl,nlq->pq", args[3], args[0], args[2], args[0]),
                               rtol=1e-12, atol=1e-12)


def _wrench_ref(points, C, nodes, b, r, block_start):
    """Per block, Σ r s and Σ s sᵀ with s = (p × Cᵀb, Cᵀb), row by row."""
    G = len(block_start) - 1
    w, Q = np.zeros((G, 6)), np.zeros((G, 6, 6))
    for g in range(G):
        for m in range(block_start[g], block_start[g + 1]):
            c = C[nodes[m]].T @ b[m]
            s = np.r_[np.cross(points[nodes[m]], c), c]
            w[g] += r[m] * s
            Q[g] += np.outer(s, s)
    return w, Q


@given(n=st.integers(1, 40), m=st.integers(0, 60), parts=st.integers(1, 5), seed=st.integers(0, 1000))
def test_wrench_blocks_match_a_row_by_row_sum(n, m, parts, seed):
    rng = np.random.default_rng(seed)
    points, C = rng.normal(size=(n, 3)), rng.normal(size=(n, 2, 3))
    nodes, b, r = rng.integers(0, n, m), rng.normal(size=(m, 2)), rng.normal(size=m)
    start = np.r_[0, np.sort(rng.integers(0, m + 1, parts - 1)), m]
    w, Q = wrench_blocks(points, C, nodes, b, r, start)
    w_ref, Q_ref = _wrench_ref(points, C, nodes, b, r, start)
    np.testing.assert_allclose(w, w_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-12, atol=1e-12)


def test_wrench_blocks_bad_input():
    points, C = np.zeros((3, 3)), np.zeros((3, 2, 3))
    ok = (points, C, [0, 1], np.zeros((2, 2)), np.zeros(2), [0, 2])
    with pytest.raises(ValueError, match="block_start"):
        wrench_blocks(*ok[:5], [0, 1])
    with pytest.raises(ValueError, match="nodes"):
        wrench_blocks(points, C, [0, 3], *ok[3:])
    with pytest.raises(ValueError, match="C must have shape"):
        wrench_blocks(points, np.zeros((3, 2, 2)), *ok[2:])
    with pytest.raises(ValueError, match="b must have shape"):
        wrench_blocks(points, C, [0, 1], np.zeros((3, 2)), *ok[4:])
