"""Accuracy metrics: how far a fit is from the silhouette and from the truth.

Silhouette overlap (:func:`iou`) needs only masks; the pose errors compare an
estimated parameter vector with the true one of a synthetic or captured
sequence, as trackers are judged on HumanEva and Human3.6M.

Examples
--------
>>> import numpy as np
>>> from silpose.engine.metrics import iou
>>> a = np.zeros((4, 4), bool); a[:2] = True
>>> b = np.zeros((4, 4), bool); b[1:3] = True
>>> round(iou(a, b), 3)
0.333
"""

from __future__ import annotations

import numpy as np

from .body import BodyModel
from .camera import Camera

__all__ = ["iou", "pose_errors"]


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two masks (1.0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def pose_errors(model: BodyModel, params, camera: Camera, truth_params, truth_joints) -> dict:
    """Errors of a pose against the truth: mean joint error in the image (px) and in 3D (mm),
    and the mean absolute error of the articulation angles (°, the root's rotation excluded).

    The joints are the kinematic tree's 17 (root, spine, neck, skull, shoulders,
    elbows, wrists, hips, knees, ankles); the end sites (head top, fingertips,
    toes) are left out, as their place depends on the hand and foot shapes.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> x = model.rest_pose()
    >>> cam = Camera.look_at((0, 1, 4), (0, 0.9, 0), width=64, height=48)
    >>> pose_errors(model, x, cam, x, model.joint_positions(x))["joint_3d_mm"]
    0.0
    """
    n = len(model.parts)
    est = model.joint_positions(params)[:n]
    truth_joints = np.asarray(truth_joints, dtype=np.float64)[:n]
    e2d = np.linalg.norm(camera.project(est).xy - camera.project(truth_joints).xy, axis=1).mean()
    e3d = 1e3 * np.linalg.norm(est - truth_joints, axis=1).mean()
    angles = slice(6, model.n_joint)
    diff = np.angle(np.exp(1j * (np.asarray(params)[angles] - np.asarray(truth_params)[angles])))
    return {"joint_2d_px": float(e2d), "joint_3d_mm": float(e3d),
            "joint_angle_deg": float(np.degrees(np.abs(diff)).mean())}
