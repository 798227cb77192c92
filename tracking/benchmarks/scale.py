"""Bench ``scale``: how the per-frame work grows with the image size and the mesh resolution.

Image sizes 320×240 to 1920×1080 with the vertical field of view fixed (the
focal length scales with the height, so the person covers the same fraction
of the image), on the default mesh; then mesh resolutions (rings × segments
per part) at 640×480. The target and start are :mod:`fit`'s (another body,
3° of joint noise). Rows: the fast-marching distance transform of the
observed silhouette beside OpenCV's exact transform (image sizes only; it does
not depend on the mesh), the z-buffer rasteriser beside ``cv2.fillConvexPoly``
per triangle, and one LM iteration (:func:`fit.one_iteration_rows`, no peer).
"""

from __future__ import annotations

import numpy as np

from silpose.engine import BodyModel, project_model
from silpose.kernels import distance_transform, rasterize
from silpose.tracking.bench import compare, suite
from silpose.tracking.benchmarks.fit import camera, frames, one_iteration_rows
from silpose.tracking.benchmarks.fmm import opencv_distance
from silpose.engine.metrics import iou
from silpose.tracking.benchmarks.raster import fill_poly

IMAGE_SIZES = ((320, 240), (640, 480), (1280, 720), (1920, 1080))
MESHES = ((8, 12), (15, 24), (24, 36), (32, 48))


def _distance_rows(cam, silhouette, repeats):
    err = np.abs(distance_transform(silhouette) - opencv_distance(silhouette))
    return compare("scale", "distance transform", f"{cam.width}x{cam.height}", {
        "silpose fmm": lambda: distance_transform(silhouette),
        "opencv exact": lambda: opencv_distance(silhouette),
    }, repeats=repeats, accuracy={"silpose fmm": {"mean_err_px": float(err.mean()),
                                                  "max_err_px": float(err.max())}})


def _raster_rows(model, cam, x, repeats):
    proj = project_model(model, x, cam, jacobian=False)
    ours = rasterize(proj.xy, proj.depth, model.triangles, cam.shape, near=cam.near).mask
    return compare("scale", "rasterize", f"{model.n_triangles} tris, {cam.width}x{cam.height}", {
        "silpose.rasterize": lambda: rasterize(proj.xy, proj.depth, model.triangles, cam.shape,
                                               near=cam.near),
        "cv2.fillConvexPoly": lambda: fill_poly(proj.xy, model.triangles, cam.shape),
    }, repeats=repeats, accuracy={"silpose.rasterize": {
        "iou_vs_cv2": round(iou(ours, fill_poly(proj.xy, model.triangles, cam.shape)), 5),
        "pixels": int(ours.sum())}},
        notes={"cv2.fillConvexPoly": "coverage only (Python loop over triangles), edge-inclusive"})


@suite("scale")
def bench_scale(quick: bool):
    repeats = 2 if quick else 7
    sizes, meshes = (IMAGE_SIZES[:2], MESHES[:2]) if quick else (IMAGE_SIZES, MESHES)
    rows = []
    model = BodyModel.default()
    for width, height in sizes:
        cam = camera(width, height)
        observed, _, start = frames(model, cam, 1)[0]
        rows += _distance_rows(cam, observed, repeats)
        rows += _raster_rows(model, cam, start, repeats)
        rows += one_iteration_rows(model, cam, observed, start, peer=False, repeats=repeats,
                                   suite_name="scale")
    cam = camera()
    for rings, segments in meshes:
        model = BodyModel.default(rings, segments)
        observed, _, start = frames(model, cam, 1)[0]
        rows += _raster_rows(model, cam, start, repeats)
        rows += one_iteration_rows(model, cam, observed, start, peer=False, repeats=repeats,
                                   suite_name="scale")
    return rows
