"""Pictures of the model: its silhouette, a shaded rendering, and an overlay on a frame.

All of them go through the z-buffer of :func:`silpose.kernels.raster.rasterize`
(paper 4.1: "we use the frame and z buffers").
"""

from __future__ import annotations

import cv2
import numpy as np

from silpose.kernels.raster import Raster, rasterize

from .body import BodyModel
from .camera import Camera, raster_groups

_PALETTE = np.array([  # BGR, one per part (cycled)
    (180, 160, 120), (170, 150, 110), (200, 170, 120), (150, 170, 200), (140, 180, 230),
    (90, 140, 230), (80, 120, 210), (70, 100, 190), (110, 200, 120), (90, 180, 100),
    (70, 160, 80), (230, 120, 90), (210, 100, 80), (190, 90, 70), (120, 200, 220),
    (100, 180, 200), (80, 160, 180)], dtype=np.float64)


def rasterize_nodes(model: BodyModel, xy, depth, camera: Camera) -> Raster:
    """The z-buffer and triangle-id buffer of the model's projected nodes.

    Front faces only: the parts are closed and wound counter-clockwise seen
    from outside, so this is the same picture for half the work.
    """
    return rasterize(xy, depth, model.triangles, camera.shape, near=camera.near, cull=1)


def rasterize_model(model: BodyModel, params, camera: Camera) -> Raster:
    """The model's z-buffer and triangle-id buffer in ``camera``."""
    return rasterize_views(model, params, [camera])[0]


def rasterize_views(model: BodyModel, params, cameras) -> list[Raster]:
    """:func:`rasterize_model` in each of ``cameras``: the mesh placed once, and the cameras of one
    image size and near plane rasterised in one launch."""
    vertices = model.mesh(model.check(params)).vertices
    out = [None] * len(cameras)
    for views in raster_groups(cameras):
        projections = [cameras[v].project(vertices) for v in views]
        rasters = rasterize_nodes(model, np.stack([p.xy for p in projections]),
                                  np.stack([p.depth for p in projections]), cameras[views[0]])
        for v, raster in zip(views, rasters):
            out[v] = raster
    return out


def render_silhouette(model: BodyModel, params, camera: Camera) -> np.ndarray:
    """bool (H, W): the pixels the model covers in ``camera``.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, render_silhouette
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=32, height=24)
    >>> mask = render_silhouette(model, model.rest_pose(), camera)
    >>> mask.shape, bool(mask[12, 16]), bool(mask[0, 0])
    ((24, 32), True, False)
    """
    return rasterize_model(model, params, camera).mask


def render_silhouettes(model: BodyModel, params, cameras) -> list[np.ndarray]:
    """:func:`render_silhouette` in each of ``cameras`` (:func:`rasterize_views`: one launch per
    image size).

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> cams = [Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=32, height=24),
    ...         Camera.look_at((4.0, 1.0, 0), (0, 0.9, 0), width=40, height=30)]
    >>> [m.shape for m in render_silhouettes(model, model.rest_pose(), cams)]
    [(24, 32), (30, 40)]
    """
    return [raster.mask for raster in rasterize_views(model, params, cameras)]


def draw_model(model: BodyModel, params, camera: Camera, background=None) -> np.ndarray:
    """A flat-shaded BGR rendering (Lambert, light from the camera), over ``background`` or grey.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, draw_model
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=32, height=24)
    >>> image = draw_model(model, model.rest_pose(), camera)
    >>> image.shape, image.dtype.name, image[0, 0].tolist()
    ((24, 32, 3), 'uint8', [235, 235, 235])
    """
    x = model.check(params)
    verts = model.mesh(x).vertices
    raster = rasterize_model(model, x, camera)
    tri = verts[model.triangles]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    to_camera = camera.center - tri.mean(axis=1)
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    shade = 0.35 + 0.65 * np.abs(np.einsum("ij,ij->i", normals, to_camera))
    colour = _PALETTE[model.triangle_part % len(_PALETTE)] * shade[:, None]
    if background is None:
        image = np.full((camera.height, camera.width, 3), 235, np.uint8)
    else:
        image = np.array(background, dtype=np.uint8, copy=True)
        if image.shape != (camera.height, camera.width, 3):
            raise ValueError(f"background must be {(camera.height, camera.width, 3)}, got {image.shape}")
    hit = raster.mask
    image[hit] = np.clip(colour[raster.triangle_id[hit]], 0, 255).astype(np.uint8)
    return image


def skeleton_segments(model: BodyModel) -> list[tuple[int, int]]:
    """Pairs of rows of :meth:`BodyModel.joint_positions` joined by a bone."""
    names = model.joint_names
    joint_of = {p.name: p.joint for p in model.parts}
    segs = [(names.index(joint_of[p.parent]), names.index(p.joint)) for p in model.parts if p.parent]
    for end, part in (("head_top", "head"), ("l_fingertip", "l_hand"), ("r_fingertip", "r_hand"),
                      ("l_toe", "l_foot"), ("r_toe", "r_foot")):
        segs.append((names.index(joint_of[part]), names.index(end)))
    return segs


def draw_overlay(frame, model: BodyModel, params, camera: Camera, *, colour=(0, 255, 255),
                 silhouette=None, mask=None) -> np.ndarray:
    """The model's outline and skeleton drawn on a copy of ``frame`` (BGR).

    With ``silhouette`` (the observed mask) its outline is drawn too, in magenta.
    ``mask`` is the model's own silhouette at ``params`` when already rendered
    (e.g. :attr:`FitResult.masks`); else it is rendered here.
    """
    image = np.array(frame, dtype=np.uint8, copy=True)
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if silhouette is not None:
        contours, _ = cv2.findContours(silhouette.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(image, contours, -1, (255, 0, 255), 1, cv2.LINE_AA)
    if mask is None:
        mask = render_silhouette(model, params, camera)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, colour, 2, cv2.LINE_AA)
    proj = camera.project(model.joint_positions(params))
    for a, b in skeleton_segments(model):
        if proj.in_front[a] and proj.in_front[b]:
            pa, pb = (tuple(int(round(v)) for v in proj.xy[i]) for i in (a, b))
            cv2.line(image, pa, pb, (0, 128, 255), 2, cv2.LINE_AA)
    for i in np.flatnonzero(proj.in_front):
        cv2.circle(image, tuple(int(round(v)) for v in proj.xy[i]), 3, (0, 0, 255), -1, cv2.LINE_AA)
    return image
