import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silpose.kernels import raster as R
from silpose.kernels import visible as V
from silpose.data import SHAPE, body_mesh


@pytest.fixture(scope="module")
def body():
    xy, z, tri = body_mesh()
    return xy, z, tri, R.rasterize(xy, z, tri, SHAPE)


def _visible_ref(raster, xy, depth, tol=1e-2, near=0.0):
    """The paper's rule in numpy: the farthest of the four surrounding z-buffer centres."""
    height, width = raster.depth.shape
    xs = np.stack([np.floor(xy[:, 0]), np.ceil(xy[:, 0])], 1)[:, :, None]
    ys = np.stack([np.floor(xy[:, 1]), np.ceil(xy[:, 1])], 1)[:, None, :]
    inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
    zb = raster.depth[np.clip(ys, 0, height - 1).astype(np.intp), np.clip(xs, 0, width - 1).astype(np.intp)]
    farthest = np.where(inside, zb, np.inf).reshape(len(xy), 4).max(1)
    return (depth > near) & (depth <= (1.0 + tol) * farthest)


def _area_gradient_ref(xy, tri):
    """∂/∂xy of Σ_t signed_area by central differences (the area is bilinear: exact up to rounding)."""
    grad = np.zeros_like(xy)
    for n in np.unique(tri):
        for k in range(2):
            up, dn = xy.copy(), xy.copy()
            up[n, k] += 0.5
            dn[n, k] -= 0.5
            grad[n, k] = R.signed_area(up, tri).sum() - R.signed_area(dn, tri).sum()
    return grad


@pytest.mark.parametrize("tol", [0.0, 1e-2, 0.3])
def test_visible_nodes_matches_numpy_rule(body, tol):
    xy, z, tri, r = body
    rng = np.random.default_rng(5)
    pts = np.vstack([xy, np.round(xy), rng.uniform(-5, 650, (5000, 2))])
    zz = np.concatenate([z, z, rng.uniform(-1, 4, 5000)])
    vis = V.visible_nodes(r, pts, zz, tol=tol)
    assert vis.dtype == bool and vis.shape == (len(pts),)
    np.testing.assert_array_equal(vis, _visible_ref(r, pts, zz, tol))
    np.testing.assert_array_equal(V.visible_nodes(r, pts, zz, tol=tol, near=1.0),
                                  _visible_ref(r, pts, zz, tol, near=1.0))
    assert V.visible_nodes(r, np.zeros((0, 2)), np.zeros(0)).shape == (0,)


def test_body_visible_area(body):
    xy, z, tri, r = body
    vis = V.visible_area(r, xy, z, tri)
    np.testing.assert_array_equal(vis.nodes, V.visible_nodes(r, xy, z))
    # closed surfaces: the nearer half wins, so mostly front-facing nodes are visible
    assert 0.3 < vis.nodes.mean() < 0.7
    np.testing.assert_array_equal(vis.triangles, vis.nodes[tri].all(1))
    seen = tri[vis.triangles]
    assert vis.area == pytest.approx(R.signed_area(xy, seen).sum(), rel=1e-12)
    # the derivative of the visible area, node by node, against differences of the shoelace sum
    some = np.unique(seen[::97])
    ref = _area_gradient_ref(xy, seen[np.isin(seen, some).any(1)])
    np.testing.assert_allclose(vis.gradient[some], ref[some], rtol=1e-9, atol=1e-9)
    hidden = np.setdiff1d(np.arange(len(xy)), seen)
    assert (vis.gradient[hidden] == 0).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 40))
def test_visible_area_random_triangles(seed, n):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-4, 36, (n, 2))
    z = rng.uniform(0.5, 3.0, n)
    tri = rng.integers(0, n, (2 * n, 3)).astype(np.int32)
    r = R.rasterize(xy, z, tri, (32, 32))
    vis = V.visible_area(r, xy, z, tri, incident=V.incidence(tri, n))
    np.testing.assert_array_equal(vis.nodes, _visible_ref(r, xy, z))
    np.testing.assert_array_equal(vis.triangles, vis.nodes[tri].all(1))
    seen = tri[vis.triangles]
    assert vis.area == pytest.approx(R.signed_area(xy, seen).sum(), abs=1e-9)
    np.testing.assert_allclose(vis.gradient, _area_gradient_ref(xy, seen), atol=1e-9)


def test_incidence_lists_every_corner_once():
    tri = np.array([[0, 1, 2], [2, 1, 3], [3, 4, 2]])
    inc = V.incidence(tri, 6)
    assert inc.start.tolist() == [0, 1, 3, 6, 8, 9, 9]
    seen = []
    for node in range(6):
        for t, nxt, prv in inc.corner[inc.start[node]:inc.start[node + 1]]:
            c = tri[t].tolist().index(node)
            assert (tri[t, (c + 1) % 3], tri[t, (c + 2) % 3]) == (nxt, prv)
            seen.append((t, c))
    assert sorted(seen) == [(t, c) for t in range(3) for c in range(3)]


def test_bad_input(body):
    xy, z, tri, r = body
    with pytest.raises(ValueError, match="tol"):
        V.visible_nodes(r, xy, z, tol=-1)
    with pytest.raises(ValueError, match="depth must have shape"):
        V.visible_area(r, xy, z[:-1], tri)
    with pytest.raises(ValueError, match="incident"):
        V.visible_area(r, xy, z, tri, incident=V.incidence(tri[:-1], len(xy)))
    with pytest.raises(ValueError, match="triangles index"):
        V.incidence(tri, 3)
