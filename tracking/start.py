"""The automatic start's candidates: upright bodies stood where the silhouette meets the floor.

With no track yet (the first frame, or after the person was lost), the tracker
fits many upright poses at once (:func:`~silpose.engine.fit.fit_batch`) and
keeps the best: :func:`standing_poses` makes them.
"""

from __future__ import annotations

import itertools

import numpy as np

from silpose.engine import BodyModel, Camera

__all__ = ["standing_poses"]


def standing_poses(model: BodyModel, camera: Camera, mask: np.ndarray, rest=None, *, headings_deg,
                   arms_deg) -> list[np.ndarray]:
    """Upright poses stood on the floor below the silhouette, at several headings and strides.

    The box's bottom-centre pixel is back-projected onto the floor y = 0
    (the feet); when its ray does not reach the floor, the depth comes from
    the box height against the model's height. Each heading of
    ``headings_deg`` is tried standing, and in mid-stride with either leg
    forward (arms swinging opposite), each with the arms down and raised
    sideways to each of ``arms_deg``, its lowest point on the floor. Shape and
    proportions are ``rest``'s (default: the model's rest pose).

    Examples
    --------
    >>> model = BodyModel.default()
    >>> cam = Camera.look_at((0, 1, 5), (0, 1, 0), width=160, height=120)
    >>> mask = np.zeros((120, 160), bool); mask[20:110, 70:90] = True
    >>> poses = standing_poses(model, cam, mask, headings_deg=(0, 90), arms_deg=())
    >>> len(poses), bool(abs(model.mesh(poses[0]).vertices[:, 1].min()) < 1e-9)
    (6, True)
    """
    rest = model.rest_pose() if rest is None else np.asarray(rest, dtype=np.float64)
    height = float(np.ptp(model.mesh(rest).vertices[:, 1]))
    ys, xs = np.nonzero(mask)
    u, v = 0.5 * (xs.min() + xs.max()), float(ys.max())
    ray = camera.R.T @ np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
    depth = camera.fy * height / max(ys.max() - ys.min() + 1, 1)   # camera-frame z of the feet
    s = -camera.center[1] / ray[1] if ray[1] < 0 else depth
    feet = camera.center + s * ray
    base = model.pose(rest, root_tx=feet[0], root_tz=feet[2])
    strides = [{}]
    for lead, trail in (("l", "r"), ("r", "l")):
        stride = {f"{lead}_hip_x": 20, f"{trail}_hip_x": -15, f"{trail}_knee": 20,
                  f"{lead}_shoulder_x": -15, f"{trail}_shoulder_x": 15}                    # degrees
        strides.append({k: np.radians(v) for k, v in stride.items()})
    arms = [{}] + [{"l_shoulder_z": np.radians(a), "r_shoulder_z": np.radians(a)} for a in arms_deg]
    lo, hi = model.limits
    out = []
    for h in headings_deg:
        for legs, lift in itertools.product(strides, arms):
            x = np.clip(model.pose(base, root_ry=np.radians(h), **{**legs, **lift}), lo, hi)
            x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()  # feet down
            out.append(x)
    return out
