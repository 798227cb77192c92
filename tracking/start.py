"""The automatic start's candidates: upright bodies stood where the silhouette meets the floor.

With no track yet (the first frame, or after the person was lost), the tracker
fits many upright poses at once (:func:`~silpose.engine.fit.fit_batch`) and
keeps the best: :func:`standing_poses` makes them, at the headings :func:`headings_facing` allows.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from silpose.engine import BodyModel, Camera

__all__ = ["headings_facing", "nearest_to_rays", "standing_poses"]


def standing_poses(model: BodyModel, camera, mask, rest=None, *, headings_deg,
                   arms_deg) -> list[np.ndarray]:
    """Upright poses stood on the floor below the silhouette, at several headings and strides.

    In one view the box's bottom-centre pixel is back-projected onto the floor
    y = 0 (the feet); when its ray does not reach the floor, the depth comes
    from the box height against the model's height. With several views
    (``camera`` and ``mask`` lists) the feet are below the point nearest to
    every view's ray through its silhouette's centroid (:func:`nearest_to_rays`):
    one view's feet pixel is a few pixels of depth, and a start misplaced by
    20 cm in walk's 4-view mocap scene faced the wrong way. Each heading of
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
    cameras = list(camera) if isinstance(camera, (list, tuple)) else [camera]
    masks = list(mask) if isinstance(mask, (list, tuple)) else [mask]
    if len(cameras) > 1:
        pixels = [np.nonzero(m)[::-1] for m in masks]                    # (xs, ys) of each view
        feet = nearest_to_rays([c.center for c in cameras],
                               [_ray(c, xs.mean(), ys.mean()) for c, (xs, ys) in zip(cameras, pixels)])
    else:
        camera, mask = cameras[0], masks[0]
        height = float(np.ptp(model.mesh(rest).vertices[:, 1]))
        ys, xs = np.nonzero(mask)
        ray = _ray(camera, 0.5 * (xs.min() + xs.max()), float(ys.max()))
        depth = camera.fy * height / max(ys.max() - ys.min() + 1, 1)   # camera-frame z of the feet
        feet = camera.center + (-camera.center[1] / ray[1] if ray[1] < 0 else depth) * ray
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


def headings_facing(headings_deg, heading: float | None) -> tuple:
    """Of the automatic start's ``headings_deg``, those within 90° of ``heading`` (radians; None: all).

    The tracker's restart of a person still followed keeps to the way they last faced. A silhouette
    does not tell a body's front from its back: under weak perspective the body turned about shows
    every camera nearly the outline it showed before, and only the track knows which way the person
    faced. Mocap, four views, dance_a's subject 3 with highlights as background (docs/BENCHMARKS.md):
    after five failed frames a start at any heading took the body turned by 174° (IoU 0.835), and
    the rest of the clip was 470 mm off; kept to the last heading's half, 49 mm over the clip.

    Examples
    --------
    >>> headings_facing((-90, 0, 90, 180), None)
    (-90, 0, 90, 180)
    >>> headings_facing(range(-150, 181, 30), math.radians(-160))
    (-150, -120, -90, 120, 150, 180)
    """
    if heading is None:
        return tuple(headings_deg)
    return tuple(h for h in headings_deg if abs(math.remainder(math.radians(h) - heading, 2 * math.pi))
                 <= math.pi / 2 + 1e-9)


def _ray(camera: Camera, u: float, v: float) -> np.ndarray:
    """The world direction of the ray through pixel ``(u, v)``, unnormalised (camera-frame z 1)."""
    return camera.R.T @ np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])


def nearest_to_rays(origins, directions) -> np.ndarray:
    """The point nearest, in the least-squares sense, to the lines ``origin + t · direction``.

    Examples
    --------
    >>> p = nearest_to_rays([(0, 1, 5), (5, 1, 0)], [(0, 0, -1), (-1, 0, 0)])
    >>> np.round(p, 6).tolist()
    [0.0, 1.0, 0.0]
    """
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c, d in zip(origins, directions):
        d = np.asarray(d, dtype=np.float64) / np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ np.asarray(c, dtype=np.float64)
    return np.linalg.solve(A, b)
