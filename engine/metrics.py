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

__all__ = ["EVAL_JOINTS", "align_similarity", "angle_errors", "eval_joints", "iou", "mpjpe", "pa_mpjpe",
           "pose_errors", "sequence_summary"]

#: The 15 joints accuracy is measured on, as HumanEva and Human3.6M do: label → body joint name.
EVAL_JOINTS = {"pelvis": "root", "thorax": "thorax", "head": "skull",
               "l_shoulder": "l_shoulder", "r_shoulder": "r_shoulder", "l_elbow": "l_elbow", "r_elbow": "r_elbow",
               "l_wrist": "l_wrist", "r_wrist": "r_wrist", "l_hip": "l_hip", "r_hip": "r_hip",
               "l_knee": "l_knee", "r_knee": "r_knee", "l_ankle": "l_ankle", "r_ankle": "r_ankle"}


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


def eval_joints(model: BodyModel) -> np.ndarray:
    """Rows of :meth:`BodyModel.joint_positions` for the 15 :data:`EVAL_JOINTS`, in their order."""
    return np.array([model.joint_names.index(name) for name in EVAL_JOINTS.values()])


def mpjpe(est, truth) -> np.ndarray:
    """Mean per-joint position error (mm) of each frame: ``est``, ``truth`` (F, J, 3) or (J, 3) in metres."""
    return 1e3 * np.linalg.norm(np.asarray(est, float) - np.asarray(truth, float), axis=-1).mean(-1)


def align_similarity(est, truth) -> np.ndarray:
    """``est`` (J, 3) moved by the similarity ``s R est + t`` nearest ``truth`` in least squares.

    Umeyama's closed form: the SVD of the centred cross-covariance, with the
    reflection excluded.
    """
    est, truth = np.asarray(est, float), np.asarray(truth, float)
    me, mt = est.mean(0), truth.mean(0)
    E, T = est - me, truth - mt
    U, S, Vt = np.linalg.svd(T.T @ E)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / max((E * E).sum(), 1e-300)
    return s * E @ R.T + mt


def pa_mpjpe(est, truth) -> np.ndarray:
    """MPJPE (mm) of each frame after aligning it to the truth by a similarity (:func:`align_similarity`).

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.random.default_rng(0).normal(size=(15, 3))
    >>> round(float(pa_mpjpe(2 * truth[None] + 1, truth[None])[0]), 6)
    0.0
    """
    est, truth = np.asarray(est, float), np.asarray(truth, float)
    if est.ndim == 2:
        return pa_mpjpe(est[None], truth[None])[0]
    return np.array([mpjpe(align_similarity(e, t), t) for e, t in zip(est, truth)])


def angle_errors(model: BodyModel, params, truth_params) -> np.ndarray:
    """Mean absolute articulation-angle error (°) of each frame (F, P), the root's rotation excluded."""
    angles = slice(6, model.n_joint)
    diff = np.asarray(params, float)[..., angles] - np.asarray(truth_params, float)[..., angles]
    return np.degrees(np.abs(np.angle(np.exp(1j * diff)))).mean(-1)


def sequence_summary(est_joints, truth_joints, *, est_2d=None, truth_2d=None, angle_deg=None, ious=None,
                     fail_mm: float = 150.0) -> dict:
    """The accuracy of a tracked sequence from per-frame arrays.

    Parameters
    ----------
    est_joints, truth_joints : (F, J, 3)
        Estimated and true 3D joints (metres), e.g. the :data:`EVAL_JOINTS`; a frame
        with no pose (the person lost) has non-finite estimates.
    est_2d, truth_2d : (F, J, 2), optional
        Their image positions (pixels).
    angle_deg, ious : (F,), optional
        Per-frame joint-angle error (:func:`angle_errors`) and silhouette IoU.
    fail_mm : float
        A frame fails when its MPJPE exceeds this.

    Returns
    -------
    dict
        ``mpjpe_mm``, ``pa_mpjpe_mm``, ``joint_2d_px``, ``joint_angle_deg``,
        ``iou`` (means over the frames with a pose; None where not given or
        none has one), ``no_pose`` (frames without one: they count as failed),
        ``failures`` (runs of failed frames), ``recover_frames`` (mean length of
        the runs that ended, None if none did), ``unrecovered`` (1 if the
        sequence ends failed) and ``drift`` (mean MPJPE of the last third over
        the first third, over their frames with a pose).

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.zeros((6, 15, 3))
    >>> est = truth.copy(); est[2:4, :, 0] = 0.2             # two frames 200 mm off
    >>> s = sequence_summary(est, truth)
    >>> s["failures"], s["recover_frames"], round(s["mpjpe_mm"], 1)
    (1, 2.0, 66.7)
    >>> est[5] = np.inf                                       # the last frame has no pose
    >>> s = sequence_summary(est, truth)
    >>> s["no_pose"], s["unrecovered"], round(s["mpjpe_mm"], 1)
    (1, 1, 80.0)
    """
    est_joints, truth_joints = np.asarray(est_joints, float), np.asarray(truth_joints, float)
    posed = np.isfinite(est_joints).all(axis=(1, 2))
    err = np.where(posed, mpjpe(np.where(posed[:, None, None], est_joints, 0.0), truth_joints), np.inf)
    failed = np.concatenate([[False], err > fail_mm, [False]])
    starts, ends = np.flatnonzero(~failed[:-1] & failed[1:]), np.flatnonzero(failed[:-1] & ~failed[1:])
    ended = ends < len(err)
    third = max(1, len(err) // 3)

    def mean(per_frame, frames=posed):   # over the frames given (None: not given, or no frame)
        return None if per_frame is None or not frames.any() else float(np.asarray(per_frame, float)[frames].mean())

    e2d = None if est_2d is None else np.linalg.norm(np.asarray(est_2d) - np.asarray(truth_2d), axis=-1).mean(-1)
    first, last = mean(err[:third], posed[:third]), mean(err[-third:], posed[-third:])
    pa = pa_mpjpe(est_joints[posed], truth_joints[posed]) if posed.any() else None
    return {"mpjpe_mm": mean(err), "pa_mpjpe_mm": None if pa is None else float(pa.mean()),
            "joint_2d_px": mean(e2d), "joint_angle_deg": mean(angle_deg), "iou": mean(ious),
            "no_pose": int((~posed).sum()), "failures": int(len(starts)),
            "recover_frames": float((ends - starts)[ended].mean()) if ended.any() else None,
            "unrecovered": int((~ended).sum()),
            "drift": float(last / first) if first and last is not None else None}
