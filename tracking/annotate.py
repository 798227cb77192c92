"""What the run log draws over a camera's images in Foxglove, and the camera it draws in.

:func:`annotations` gathers one frame's 2D drawings: the model's joints and
bones projected by the camera (the projection P of the paper's eq. 1), the
outline of the model's silhouette and of the observed one, and a status line;
:func:`calibration` is the camera as Foxglove's ``CameraCalibration`` holds it.
Both are plain records (:class:`~silpose.tracking.log.schema.Annotations`,
:class:`~silpose.tracking.log.schema.Calibration`) that the log encodes.
"""

from __future__ import annotations

import cv2
import numpy as np

from silpose.engine import BodyModel, Camera, render_silhouette
from silpose.engine.render import skeleton_segments

from .log.schema import CAMERA_FRAME, Annotations, Calibration

__all__ = ["annotations", "calibration", "outline", "status_text"]

#: Largest distance (px) of an outline's simplified polygon from the mask's boundary.
OUTLINE_TOLERANCE_PX = 0.7


def calibration(camera: Camera, frame_id: str = CAMERA_FRAME) -> Calibration:
    """The camera's intrinsics, size and pose for the log (no distortion: the pinhole model).

    Examples
    --------
    >>> cal = calibration(Camera.look_at((0, 1, 4), (0, 1, 0), width=64, height=48))
    >>> cal.frame_id, cal.width, cal.P.shape
    ('camera', 64, (3, 4))
    """
    return Calibration(frame_id, camera.K, camera.width, camera.height, camera.R, camera.t)


def outline(mask: np.ndarray | None) -> list[np.ndarray]:
    """The outer boundaries of a bool mask as closed polygons (N, 2) of pixel centres,
    simplified to within :data:`OUTLINE_TOLERANCE_PX`; polygons under 3 points are dropped.

    Examples
    --------
    >>> m = np.zeros((8, 8), bool); m[2:6, 1:5] = True
    >>> outline(m)[0].tolist()
    [[1.0, 2.0], [1.0, 5.0], [4.0, 5.0], [4.0, 2.0]]
    """
    if mask is None or not mask.any():
        return []
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    polygons = (cv2.approxPolyDP(c, OUTLINE_TOLERANCE_PX, True).reshape(-1, 2) for c in contours)
    return [p.astype(np.float64) for p in polygons if len(p) >= 3]


def status_text(index: int, status: str, iou: float | None = None, energy: float | None = None) -> str:
    """One status line: frame index, fit status, IoU and energy where known.

    Examples
    --------
    >>> status_text(12, "converged", 0.91234, 3.5)
    'frame 12  converged  IoU 0.912  E 3.5'
    """
    parts = [f"frame {index}", str(status)]
    if iou is not None and np.isfinite(iou):
        parts.append(f"IoU {iou:.3f}")
    if energy is not None and np.isfinite(energy):
        parts.append(f"E {energy:.4g}")
    return "  ".join(parts)


def annotations(model: BodyModel, params, camera: Camera, *, mask: np.ndarray | None = None,
                silhouette: np.ndarray | None = None, text: str = "") -> Annotations:
    """One frame's drawings: joints, bones and outline of the model at ``params`` (none when
    ``params`` is None), the outline of the observed ``silhouette``, and ``text``.

    ``mask`` is the model's own silhouette at ``params`` when already rendered
    (e.g. :attr:`FitResult.masks`); else it is rendered here. Joints behind the
    camera are left out, and so is a bone with an end behind it.

    Examples
    --------
    >>> model = BodyModel.default(rings=4, segments=6)
    >>> cam = Camera.look_at((0, 1, 4), (0, 1, 0), width=96, height=72)
    >>> ann = annotations(model, model.rest_pose(), cam, text="frame 0")
    >>> ann.joints.shape, ann.bones.shape[1:], len(ann.contours) >= 1
    ((22, 2), (2, 2), True)
    """
    observed = outline(silhouette)
    if params is None:
        return Annotations(np.zeros((0, 2)), np.zeros((0, 2, 2)), (), observed, text)
    x = model.check(params)
    proj = camera.project(model.joint_positions(x))
    pairs = np.array(skeleton_segments(model))
    seen = proj.in_front[pairs].all(axis=1)
    if mask is None:
        mask = render_silhouette(model, x, camera)
    return Annotations(proj.xy[proj.in_front], proj.xy[pairs[seen]], outline(mask), observed, text)
