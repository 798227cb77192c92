"""Benchmarks of the rasteriser, the field sampler, the accumulator and the nearest-point search (suite ``kernels``).

Peers: ``cv2.fillConvexPoly`` per triangle (coverage only, no depth; OpenCV fills
edge-inclusive, so its mask is ~0.5 px fatter all round) for
:func:`~silpose.kernels.raster.rasterize`; ``scipy.ndimage.map_coordinates``
(cubic B-spline, value only) for :func:`~silpose.kernels.sample.sample_field`;
``np.einsum`` for :func:`~silpose.kernels.accumulate.accumulate`; scipy's ``cKDTree`` for
:func:`~silpose.kernels.nearest.nearest_points`.
"""

import cv2
import numpy as np

from silpose.engine.metrics import iou
from silpose.data import SHAPE, body_mesh
from silpose.tracking.bench import Row, Skip, compare, suite

def fill_poly(xy, triangles, shape):
    """OpenCV coverage of the same triangles, no depth: one ``cv2.fillConvexPoly`` each.

    (A single ``cv2.fillPoly`` call over all triangles fills by even-odd parity, so
    it empties every pixel covered an even number of times: both sides of a closed
    mesh. Hence one call per triangle, 8 fractional bits.)
    """
    import cv2

    img = np.zeros(shape, np.uint8)
    for tri in np.round(xy[triangles] * 256).astype(np.int32):
        cv2.fillConvexPoly(img, tri, 1, lineType=cv2.LINE_8, shift=8)
    return img.astype(bool)


@suite("kernels")
def rasterize_rows(quick: bool) -> list[Row]:
    from silpose.kernels import raster, runtime

    runtime.ensure()
    xy, z, triangles = body_mesh()
    ours = raster.rasterize(xy, z, triangles, SHAPE).mask
    peer = fill_poly(xy, triangles, SHAPE)
    size = f"{len(triangles)} tris, 640x480"
    return compare("kernels", "rasterize", size, {
        "silpose.rasterize": lambda: raster.rasterize(xy, z, triangles, SHAPE),
        "cv2.fillConvexPoly": lambda: fill_poly(xy, triangles, SHAPE),
    }, repeats=3 if quick else 15,
        accuracy={"silpose.rasterize": {"iou_vs_cv2": round(iou(ours, peer), 5),
                                        "pixels": int(ours.sum())}},
        notes={"cv2.fillConvexPoly": "coverage only (Python loop over triangles), edge-inclusive"})


@suite("kernels")
def rasterize_body_rows(quick: bool) -> list[Row]:
    """The default body model as the fit renders it: back faces culled (same mask, half the work)."""
    from silpose.engine import BodyModel, Camera
    from silpose.kernels import raster

    model = BodyModel.default()
    cam = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=SHAPE[1], height=SHAPE[0])
    x = model.pose(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3)
    p = cam.project(model.mesh(x).vertices)
    tris = model.triangles
    ours = raster.rasterize(p.xy, p.depth, tris, SHAPE, cull=1).mask
    same = bool((ours == raster.rasterize(p.xy, p.depth, tris, SHAPE).mask).all())
    peer = fill_poly(p.xy, tris, SHAPE)
    return compare("kernels", "rasterize default body", f"{len(tris)} tris, 640x480", {
        "silpose.rasterize (cull=1)": lambda: raster.rasterize(p.xy, p.depth, tris, SHAPE, cull=1),
        "silpose.rasterize (no culling)": lambda: raster.rasterize(p.xy, p.depth, tris, SHAPE),
        "cv2.fillConvexPoly": lambda: fill_poly(p.xy, tris, SHAPE),
    }, repeats=3 if quick else 15,
        accuracy={"silpose.rasterize (cull=1)": {"iou_vs_cv2": round(iou(ours, peer), 5),
                                                 "mask_equal_to_unculled": same}},
        notes={"cv2.fillConvexPoly": "coverage only (Python loop over triangles), edge-inclusive"})


def _field(shape=SHAPE):
    """A smooth distance-like field: distance to an ellipse-shaped blob."""
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    r = np.hypot((xx - 320) / 90.0, (yy - 240) / 200.0)
    return (np.maximum(r - 1.0, 0.0) * 120.0).astype(np.float32)


@suite("kernels")
def sample_rows(quick: bool) -> list[Row]:
    from silpose.kernels import runtime, sample

    runtime.ensure()
    field = _field()
    pts = np.random.default_rng(0).uniform([0, 0], [639, 479], (10_000, 2))

    def scipy_cubic():
        try:
            from scipy import ndimage
        except ImportError as exc:
            raise Skip("scipy not installed") from exc
        return ndimage.map_coordinates(field, [pts[:, 1], pts[:, 0]], order=3, mode="nearest")

    value = sample.sample_field(field, pts)[0]
    try:
        diff = float(np.abs(value - scipy_cubic()).max())
    except Skip:
        diff = None
    return compare("kernels", "sample_field", "10000 points, 640x480", {
        "silpose.sample_field": lambda: sample.sample_field(field, pts),
        "scipy.map_coordinates(order=3)": scipy_cubic,
    }, repeats=3 if quick else 15,
        accuracy={"silpose.sample_field": {} if diff is None else {"max_abs_diff_vs_scipy": diff}},
        notes={"silpose.sample_field": "Catmull-Rom value + gradient + Hessian",
               "scipy.map_coordinates(order=3)": "cubic B-spline (prefiltered), value only"})


@suite("kernels")
def accumulate_rows(quick: bool) -> list[Row]:
    from silpose.kernels.accumulate import accumulate
    from silpose.kernels import runtime

    runtime.ensure()
    rng = np.random.default_rng(0)
    n, p = 10_000, 32
    J, v = rng.normal(size=(n, 2, p)), rng.normal(size=(n, 2))
    M, w = rng.normal(size=(n, 2, 2)), rng.uniform(size=n)

    def peer():
        g = np.einsum("n,nkp,nk->p", w, J, v, optimize=True)
        H = np.einsum("n,nkp,nkl,nlq->pq", w, J, M, J, optimize=True)
        return g, H

    g, H = accumulate(J, v, M, w)
    g0, H0 = peer()
    rel = max(float(np.abs(g - g0).max() / np.abs(g0).max()),
              float(np.abs(H - H0).max() / np.abs(H0).max()))
    return compare("kernels", "accumulate", f"{n} points x {p} params", {
        "silpose.accumulate": lambda: accumulate(J, v, M, w),
        "np.einsum(optimize=True)": peer,
    }, repeats=3 if quick else 15,
        accuracy={"silpose.accumulate": {"max_rel_diff_vs_einsum": rel}})


@suite("kernels")
def nearest_rows(quick: bool) -> list[Row]:
    """The explanation term's query: nearest projected node for every silhouette pixel outside the model."""
    from silpose.kernels import nearest_points, rasterize

    xy, z, tri = body_mesh()
    covered = rasterize(xy, z, tri, SHAPE).mask
    grown = cv2.dilate(covered.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0   # 4 px wider all round
    qy, qx = np.nonzero(grown & ~covered)
    queries = np.stack([qx, qy], 1).astype(np.float64)

    def kd_tree():
        try:
            from scipy.spatial import cKDTree
        except ImportError as exc:
            raise Skip("scipy not installed") from exc
        return cKDTree(xy, balanced_tree=False, compact_nodes=False).query(queries)

    ours = nearest_points(xy, queries)
    try:
        ref = kd_tree()
        accuracy = {"max_distance_diff_vs_kdtree": float(np.abs(ours[1] - ref[0]).max()),
                    "same_node_share": float(np.mean(ours[0] == ref[1]))}
    except Skip:
        accuracy = {}
    return compare("kernels", "nearest node per pixel", f"{len(xy)} nodes, {len(queries)} pixels", {
        "silpose.nearest_points": lambda: nearest_points(xy, queries),
        "scipy cKDTree (build + query)": kd_tree,
    }, repeats=3 if quick else 15, accuracy={"silpose.nearest_points": accuracy},
        notes={"silpose.nearest_points": "grid of 4 px cells, exact; what the explanation term runs"})


@suite("kernels")
def nearest_batch_rows(quick: bool) -> list[Row]:
    """The explanation term of a batch of hypotheses: every member's pixels against its own nodes,
    in one launch, beside one launch per member."""
    from silpose.kernels import nearest_points, nearest_points_batch, rasterize

    xy, z, tri = body_mesh()
    rng = np.random.default_rng(14)
    members = 8 if quick else 64
    points, queries = [], []
    for _ in range(members):           # the body moved a little, and the pixels it misses then
        moved = xy + rng.normal(0, 3, 2) + rng.normal(0, 0.5, xy.shape)
        covered = rasterize(moved, z, tri, SHAPE).mask
        grown = cv2.dilate(covered.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        qy, qx = np.nonzero(grown & ~covered)
        points.append(moved)
        queries.append(np.stack([qx, qy], 1).astype(np.float64))
    batch = nearest_points_batch(points, queries)
    alone = [nearest_points(p, q) for p, q in zip(points, queries)]
    same = all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(batch, alone))
    return compare("kernels", "nearest node per pixel, a batch", f"{members} members, {len(xy)} nodes each", {
        "silpose.nearest_points_batch": lambda: nearest_points_batch(points, queries),
        "silpose.nearest_points, one launch per member": lambda: [nearest_points(p, q)
                                                                  for p, q in zip(points, queries)],
    }, repeats=3 if quick else 9, accuracy={"silpose.nearest_points_batch": {"same_as_alone": same}},
        notes={"silpose.nearest_points_batch": "one launch, each member on its own grid; what a batch's "
               "explanation term runs"})
