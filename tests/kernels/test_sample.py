import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from silpose.kernels.sample import sample_field

H_, W_ = 11, 14
FIELD = np.random.default_rng(5).normal(size=(H_, W_)).astype(np.float32) * 3


def fd(points, h=1e-5):
    """Central differences of value -> grad and grad -> hess."""
    g = np.empty((len(points), 2))
    hs = np.empty((len(points), 2, 2))
    for a, e in enumerate(np.eye(2)):
        vp, gp, _ = sample_field(FIELD, points + h * e)
        vm, gm, _ = sample_field(FIELD, points - h * e)
        g[:, a] = (vp - vm) / (2 * h)
        hs[:, :, a] = (gp - gm) / (2 * h)
    return g, hs


def away_from_borders(p, margin=1e-3):
    """Drop points within ``margin`` of a cell border or the image border (Hessian jumps)."""
    frac = np.abs(p - np.round(p))
    return p[(frac > margin).all(1)]


def test_values_at_integer_points():
    yy, xx = np.mgrid[:H_, :W_]
    v, _, _ = sample_field(FIELD, np.stack([xx.ravel(), yy.ravel()], 1).astype(float))
    np.testing.assert_allclose(v, FIELD.ravel(), rtol=0, atol=1e-6)


def test_derivatives_match_finite_differences():
    p = away_from_borders(np.random.default_rng(1).uniform(-6, 20, (400, 2)))
    _, g, hs = sample_field(FIELD, p)
    g_fd, h_fd = fd(p)
    np.testing.assert_allclose(g, g_fd, atol=1e-5)
    np.testing.assert_allclose(hs, h_fd, atol=1e-4)
    np.testing.assert_allclose(hs, hs.transpose(0, 2, 1))


def test_quadratic_reproduced_inside():
    yy, xx = np.mgrid[:H_, :W_].astype(float)
    f = (0.3 * xx ** 2 - 0.2 * xx * yy + 0.1 * yy ** 2 + xx).astype(np.float32)
    p = np.random.default_rng(2).uniform([1, 1], [W_ - 2, H_ - 2], (100, 2))
    v, g, hs = sample_field(f, p)
    x, y = p.T
    np.testing.assert_allclose(v, 0.3 * x ** 2 - 0.2 * x * y + 0.1 * y ** 2 + x, atol=1e-4)
    np.testing.assert_allclose(g, np.stack([0.6 * x - 0.2 * y + 1, -0.2 * x + 0.2 * y], 1), atol=1e-4)
    np.testing.assert_allclose(hs, np.broadcast_to([[0.6, -0.2], [-0.2, 0.2]], hs.shape), atol=1e-4)


@given(c=st.integers(0, W_ - 1), y=st.floats(-3, H_ + 2), eps=st.sampled_from([1e-7, 1e-9]))
def test_continuity_across_columns_and_border(c, y, eps):
    lo = sample_field(FIELD, np.array([[c - eps, y]]))
    hi = sample_field(FIELD, np.array([[c + eps, y]]))
    assert abs(lo[0][0] - hi[0][0]) < 1e-5                 # value continuous everywhere
    if 0 < c < W_ - 1:                                      # C1 inside: gradient too
        np.testing.assert_allclose(lo[1], hi[1], atol=1e-5)


@given(x=st.floats(-1e6, 1e6), y=st.floats(-1e6, 1e6))
def test_anywhere_finite_and_distance_like(x, y):
    v, g, hs = sample_field(FIELD, np.array([[x, y]]))
    assert np.isfinite(v).all() and np.isfinite(g).all() and np.isfinite(hs).all()
    c = np.clip([x, y], 0, [W_ - 1, H_ - 1])
    inner = sample_field(FIELD, c[None])[0][0]
    assert v[0] == pytest.approx(inner + np.hypot(x - c[0], y - c[1]), rel=1e-9, abs=1e-6)


def test_outside_derivatives():
    p = np.array([[-3.3, 4.4], [W_ + 2.2, 7.7], [5.5, -2.1], [-2.0, -3.0], [W_ + 1.5, H_ + 4.0]])
    _, g, hs = sample_field(FIELD, p)
    g_fd, h_fd = fd(p)
    np.testing.assert_allclose(g, g_fd, atol=1e-5)
    np.testing.assert_allclose(hs, h_fd, atol=1e-4)


def test_empty_points():
    v, g, hs = sample_field(FIELD, np.zeros((0, 2)))
    assert v.shape == (0,) and g.shape == (0, 2) and hs.shape == (0, 2, 2)


@pytest.mark.parametrize("field, points, match", [
    (np.full((4, 4), np.inf, np.float32), np.zeros((1, 2)), "infinite"),
    (np.zeros(4), np.zeros((1, 2)), "field must be"),
    (np.zeros((0, 4)), np.zeros((1, 2)), "field must be"),
    (np.zeros((4, 4)), np.zeros((1, 3)), "points must have shape"),
    (np.zeros((4, 4)), np.array([[np.nan, 1.0]]), "NaN"),
    (np.zeros((4, 4)), np.array([["a", "b"]]), "real numbers"),
])
def test_bad_input(field, points, match):
    with pytest.raises(ValueError, match=match):
        sample_field(field, points)


def test_without_the_hessian_value_and_gradient_are_the_same():
    rng = np.random.default_rng(3)
    p = rng.uniform(-5, FIELD.shape[1] + 5, (200, 2))
    v, g, hs = sample_field(FIELD, p)
    v2, g2, none = sample_field(FIELD, p, hessian=False)
    assert none is None and hs.shape == (200, 2, 2)
    np.testing.assert_allclose(v, v2, rtol=1e-13, atol=1e-13)   # the same sums, compiled apart
    np.testing.assert_allclose(g, g2, rtol=1e-13, atol=1e-13)
