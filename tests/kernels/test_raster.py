import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from silpose.kernels import raster as R
from silpose.data import SHAPE, body_mesh


def convex_fill(xy, triangles, shape, scale=1):
    """cv2.fillConvexPoly per triangle (edge-inclusive) at ``scale`` x, sampled at our pixel centres."""
    img = np.zeros((shape[0] * scale, shape[1] * scale), np.uint8)
    for tri in np.round(xy[triangles] * scale * 256).astype(np.int32):
        cv2.fillConvexPoly(img, tri, 1, lineType=cv2.LINE_8, shift=8)
    return img[::scale, ::scale].astype(bool)


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.fixture(scope="module")
def body():
    xy, z, tri = body_mesh()
    return xy, z, tri, R.rasterize(xy, z, tri, SHAPE)


def test_body_mesh_matches_opencv(body):
    xy, z, tri, r = body
    assert len(tri) >= 10_000
    # cv2 fills every pixel an edge touches (about +0.5 px all round); at 16x and
    # sampled at pixel centres that bias shrinks to 1/32 px
    ref = convex_fill(xy, tri, SHAPE, scale=16)
    assert iou(r.mask, ref) >= 0.995
    assert not (r.mask & ~ref).any()          # we never cover a centre cv2 leaves out


def test_body_buffers_consistent(body):
    xy, z, tri, r = body
    assert r.depth.dtype == np.float32 and r.triangle_id.dtype == np.int32
    assert np.isinf(r.depth[~r.mask]).all() and np.isfinite(r.depth[r.mask]).all()
    assert R.triangle_pixel_area(r, len(tri)).sum() == r.mask.sum()
    # the winning depth lies within the owning triangle's vertex depth range
    ys, xs = np.nonzero(r.mask)
    zt = z[tri[r.triangle_id[ys, xs]]]
    assert (r.depth[ys, xs] >= zt.min(1) - 1e-5).all() and (r.depth[ys, xs] <= zt.max(1) + 1e-5).all()


def test_deterministic(body):
    xy, z, tri, r = body
    again = R.rasterize(xy, z, tri, SHAPE)
    np.testing.assert_array_equal(again.triangle_id, r.triangle_id)
    np.testing.assert_array_equal(again.depth, r.depth)


@given(x0=st.integers(-5, 30), y0=st.integers(-5, 20), w=st.integers(1, 30), h=st.integers(1, 20),
       flip=st.booleans())
def test_rectangle_exact(x0, y0, w, h, flip):
    xy = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], float)
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    if flip:
        tri = tri[:, ::-1]
    r = R.rasterize(xy, np.ones(4), tri, (24, 32))
    ref = np.zeros((24, 32), bool)
    ref[max(y0, 0):max(y0 + h, 0), max(x0, 0):max(x0 + w, 0)] = True
    np.testing.assert_array_equal(r.mask, ref)


def test_overlap_depth_order_both_ways():
    xy = np.array([[2, 2], [20, 2], [2, 20], [6, 6], [24, 6], [6, 24]], float)
    tri = np.array([[0, 1, 2], [3, 4, 5]])
    for near_first, far in ((0, 1), (1, 0)):
        z = np.where(np.arange(6) < 3, 1.0 if near_first == 0 else 2.0, 2.0 if near_first == 0 else 1.0)
        r = R.rasterize(xy, z, tri, (30, 30))
        assert r.triangle_id[10, 10] == near_first and r.depth[10, 10] == pytest.approx(1.0)
        assert r.triangle_id[3, 3] == 0 and r.triangle_id[20, 8] == 1
        # the nearer triangle is visible, the other one's interior node-free test:
        area = R.triangle_pixel_area(r, 2)
        alone = R.triangle_pixel_area(R.rasterize(xy, z, tri[[far]], (30, 30)), 1)[0]
        assert area[far] < alone


def test_signed_area_single_triangle():
    xy = np.array([[3.2, 4.1], [40.7, 9.3], [12.5, 33.9]])
    tri = np.array([[0, 1, 2]])
    a = R.signed_area(xy, tri)[0]
    shoelace = 0.5 * ((xy[1, 0] - xy[0, 0]) * (xy[2, 1] - xy[0, 1])
                      - (xy[2, 0] - xy[0, 0]) * (xy[1, 1] - xy[0, 1]))
    assert a == pytest.approx(shoelace) and a > 0          # clockwise on screen (y down)
    assert R.signed_area(xy, tri[:, ::-1])[0] == pytest.approx(-a)
    r = R.rasterize(xy, np.ones(3), tri, (48, 48))
    assert R.triangle_pixel_area(r, 1)[0] == pytest.approx(a, rel=0.05)


def test_fan_no_cracks_no_double_cover():
    rng = np.random.default_rng(3)
    k = 37
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    rad = rng.uniform(8, 20, k)
    centre = np.array([25.37, 24.81])
    ring = centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    xy = np.vstack([centre, ring])
    tri = np.stack([np.zeros(k, int), 1 + np.arange(k), 1 + (np.arange(k) + 1) % k], 1)
    r = R.rasterize(xy, np.ones(len(xy)), tri, (50, 50))
    assert R.triangle_pixel_area(r, k).sum() == r.mask.sum()
    # coverage equals the star polygon's (centre test, both edge-inclusive cv2 at 16x)
    poly = np.zeros((800, 800), np.uint8)
    cv2.fillPoly(poly, [np.round(ring * 16 * 256).astype(np.int32)], 1, shift=8)
    assert iou(r.mask, poly[::16, ::16].astype(bool)) > 0.98
    # every pixel centre strictly inside the star is counted exactly once: count
    # per-triangle coverage rendering each triangle alone
    alone = sum(R.rasterize(xy, np.ones(len(xy)), tri[[t]], (50, 50)).mask.astype(int)
                for t in range(k))
    assert alone.max() == 1
    np.testing.assert_array_equal(alone.astype(bool), r.mask)


def test_shared_edges_on_pixel_centres():
    # a grid of squares split into triangles with edges through pixel centres
    g = np.stack(np.meshgrid(np.arange(0, 33, 4.0), np.arange(0, 25, 4.0)), -1).reshape(-1, 2)
    nx = 9
    cells = [(j * nx + i) for j in range(6) for i in range(8)]
    tri = np.concatenate([[[c, c + 1, c + nx + 1], [c, c + nx + 1, c + nx]] for c in cells])
    alone = sum(R.rasterize(g, np.ones(len(g)), tri[[t]], (30, 40)).mask.astype(int)
                for t in range(len(tri)))
    ref = np.zeros((30, 40), int)
    ref[:24, :32] = 1
    np.testing.assert_array_equal(alone, ref)


def test_near_plane_clipping():
    # a floor quad in camera space running from behind the camera to far ahead
    f, cx, cy = 100.0, 32.0, 24.0
    X = np.array([[-1, 1, -2], [1, 1, -2], [1, 1, 10], [-1, 1, 10]], float)
    xy = np.stack([f * X[:, 0] / X[:, 2] + cx, f * X[:, 1] / X[:, 2] + cy], 1)
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    r = R.rasterize(xy, X[:, 2], tri, (48, 64), near=0.1)
    # exact reference: pixel centre (u, v) sees the plane y = 1 at z = f / (v - cy),
    # inside the quad when |x| <= 1 and near <= z <= 10
    v, u = np.mgrid[:48, :64].astype(float)
    below = v > cy
    zr = np.where(below, f / np.where(below, v - cy, 1.0), np.inf)
    inside = below & (zr >= 0.1) & (zr <= 10) & (np.abs(u - cx) <= f / zr)
    # pixel centres within 1.5 px of the quad's image outline may go either way
    edge = (np.abs(np.abs(u - cx) - f / zr) < 1.5) | (np.abs(v - (cy + f / 10)) < 1.5)
    assert (r.mask == inside)[~edge].all()
    assert inside.sum() > 300 and r.mask.sum() >= 0.9 * inside.sum()
    np.testing.assert_allclose(r.depth[inside & ~edge], zr[inside & ~edge], rtol=1e-3)
    # wholly behind the near plane: nothing at all
    empty = R.rasterize(xy, np.full(4, -1.0), tri, (48, 64))
    assert not empty.mask.any()


def test_partly_outside():
    xy = np.array([[-50.0, -40.0], [70.0, 10.0], [10.0, 90.0]])
    tri = np.array([[0, 1, 2]])
    r = R.rasterize(xy, np.ones(3), tri, (40, 50))
    ref = convex_fill(xy + [60, 60], tri, (160, 170), scale=8)[60:100, 60:110]
    assert iou(r.mask, ref) > 0.99
    far = R.rasterize(np.array([[1e6, 1e6], [1e6 + 5, 1e6], [1e6, 1e6 + 5]]), np.ones(3), tri, (40, 50))
    assert not far.mask.any()


def test_empty_inputs():
    r = R.rasterize(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3), int), (5, 6))
    assert not r.mask.any() and r.depth.shape == (5, 6)


@pytest.mark.parametrize("args, match", [
    ((np.zeros((3, 3)), np.ones(3), [[0, 1, 2]], (4, 4)), "xy must have shape"),
    ((np.array([[0, 0], [np.nan, 1], [1, 0]]), np.ones(3), [[0, 1, 2]], (4, 4)), "NaN"),
    ((np.zeros((3, 2)), np.ones(2), [[0, 1, 2]], (4, 4)), "depth must have shape"),
    ((np.zeros((3, 2)), np.array([1, np.nan, 1]), [[0, 1, 2]], (4, 4)), "depth contains NaN"),
    ((np.zeros((3, 2)), np.ones(3), [[0, 1, 3]], (4, 4)), "outside"),
    ((np.zeros((3, 2)), np.ones(3), [[0.0, 1, 2]], (4, 4)), "integer"),
    ((np.zeros((3, 2)), np.ones(3), [[0, 1]], (4, 4)), "triangles must have shape"),
    ((np.zeros((3, 2)), np.ones(3), [[0, 1, 2]], (0, 4)), "shape must be"),
    ((np.array([["a", "b"]] * 3), np.ones(3), [[0, 1, 2]], (4, 4)), "real numbers"),
])
def test_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        R.rasterize(*args)


def test_bad_near():
    with pytest.raises(ValueError, match="near"):
        R.rasterize(np.zeros((3, 2)), np.ones(3), [[0, 1, 2]], (4, 4), near=0)


def test_cull_skips_one_winding_only():
    xy = np.array([[2.0, 2.0], [20.0, 3.0], [5.0, 18.0]])
    z = np.ones(3)
    ccw, cw = np.array([[0, 1, 2]]), np.array([[0, 2, 1]])
    area = R.signed_area(xy, ccw)[0]
    for tri, sign in ((ccw, np.sign(area)), (cw, -np.sign(area))):
        full = R.rasterize(xy, z, tri, (24, 24)).mask
        assert full.any()
        assert not R.rasterize(xy, z, tri, (24, 24), cull=int(sign)).mask.any()
        assert np.array_equal(R.rasterize(xy, z, tri, (24, 24), cull=-int(sign)).mask, full)
    with pytest.raises(ValueError, match="cull"):
        R.rasterize(xy, z, ccw, (24, 24), cull=2)


def test_the_box_holds_every_covered_pixel(body):
    xy, z, tri, r = body
    y0, y1, x0, x1 = r.box
    assert r.box_depth.shape == r.box_id.shape == (y1 - y0, x1 - x0)
    assert r.covered == r.mask.sum() == r.mask[y0:y1, x0:x1].sum() > 0
    np.testing.assert_array_equal(r.triangle_id[y0:y1, x0:x1], r.box_id)
    rng = np.random.default_rng(0)
    xs, ys = rng.integers(0, SHAPE[1], 5000), rng.integers(0, SHAPE[0], 5000)
    np.testing.assert_array_equal(r.covers(xs, ys), r.mask[ys, xs])
    off = R.rasterize(xy + 10 * SHAPE[1], z, tri, SHAPE)      # wholly outside the image
    assert off.covered == 0 and off.box_depth.size == 0 and not off.mask.any()
    assert not off.covers(xs, ys).any() and np.isinf(off.depth).all()
