"""The factored node Jacobian against the explicit (N, 2, K) one from the projection kernel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silpose.engine import BodyModel, Camera, project_model
from silpose.engine.jacobian import vjp_rows


@pytest.fixture(scope="module")
def model():
    return BodyModel.default(6, 10)


CAM = Camera.look_at((0.4, 1.3, 4.5), (0, 0.9, 0), width=320, height=240)


def _columns(model, with_shape: bool):
    cols = np.r_[np.flatnonzero(model.estimated), np.arange(model.proportion_slice.start, model.proportion_slice.stop)]
    if with_shape:
        cols = np.r_[cols, [model.index[n] for n in ("l_thigh.a2", "chest.bend_k", "head.e1")]]
    return cols


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), with_shape=st.booleans(), m=st.integers(0, 300))
def test_products_match_the_dense_jacobian(model, seed, with_shape, m):
    rng = np.random.default_rng(seed)
    x = model.rest_pose()
    lo, hi = model.limits
    j = slice(6, model.n_joint)
    x[j] = lo[j] + (hi[j] - lo[j]) * rng.uniform(0.3, 0.7, model.n_joint - 6)
    x[model.index["root_ry"]] = rng.uniform(-np.pi, np.pi)
    cols = _columns(model, with_shape)
    J = project_model(model, x, CAM, columns=cols).jacobian
    D = project_model(model, x, CAM, columns=cols, dense=True).jacobian.dense
    np.testing.assert_allclose(J.dense, D, rtol=0, atol=1e-9)
    scale = np.abs(D).max()

    a = rng.normal(size=(model.n_nodes, 2)) * (rng.uniform(size=(model.n_nodes, 1)) < 0.3)
    (g, _), = J.normal_equations(vjp_rows(a))
    np.testing.assert_allclose(g, a.ravel() @ D.reshape(-1, cols.size), rtol=0, atol=1e-9 * scale)

    nodes = rng.integers(0, model.n_nodes, m)               # unsorted, with repeats
    b, r = rng.normal(size=(m, 2)), rng.normal(size=m)
    rows = np.einsum("mr,mrk->mk", b, D[nodes])
    np.testing.assert_allclose(J.rows(nodes, b), rows, rtol=0, atol=1e-9 * scale)
    half = m // 2          # two sets in one call, each as if alone
    (g, H), (g1, H1) = J.normal_equations((nodes, b, r), (nodes[:half], b[:half], r[:half]))
    np.testing.assert_allclose(g, rows.T @ r, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(H, rows.T @ rows, rtol=0, atol=1e-8 * scale**2)
    np.testing.assert_allclose(g1, rows[:half].T @ r[:half], rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(H1, rows[:half].T @ rows[:half], rtol=0, atol=1e-8 * scale**2)


def test_nodes_behind_the_camera_have_zero_rows(model):
    x = model.rest_pose()
    behind = Camera.look_at((0, 1.0, 0.05), (0, 1.0, 4.0), width=320, height=240)   # inside the body
    proj = project_model(model, x, behind)
    out = ~proj.in_front
    assert out.any()
    assert not proj.jacobian.rows(np.flatnonzero(out), np.ones((out.sum(), 2))).any()
