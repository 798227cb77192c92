"""The person's size: overall height and limb widths, from several frames together.

The paper fixes the shape ``x_d`` and proportions ``x_i`` of a default body
(sec. 2.1); a real person is taller or shorter, broader or slimmer. With a
camera that knows the floor (given, or :mod:`selfcalib`), the size is
measured per frame against the model itself:

1. the observed silhouette's stature in metres: its foot point
   (:func:`~silpose.engine.selfcalib.head_foot`) back-projected onto the
   floor ``y = 0``, its head point lifted on the vertical above it;
2. the model's stature measured the same way on its own rendering at that
   frame's estimated pose, moved on the floor so that its foot point is the
   observed one. The ratio is the frame's height scale: the biases of the
   measurement (the near foot lowest in the image, the top of the head seen
   from above) and the pose (a stride, a bent knee) are the same on both sides
   and cancel, and no fit's depth (a small body near the camera looks like a
   big one far away) enters;
3. the body scaled by the median ratio (:func:`scaled_body`) is rendered
   again; the ratio of the silhouette areas, over that of the heights, is the
   frame's width scale.

Medians over the frames keep one bad pose or one merged silhouette from
leaking into the shape.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .body import PROPORTIONS, BodyModel
from .camera import Camera
from .render import render_silhouette
from .selfcalib import head_foot

__all__ = ["BodySize", "estimate_body_size", "scaled_body", "stature"]


def scaled_body(model: BodyModel, height: float = 1.0, width: float = 1.0) -> tuple[BodyModel, np.ndarray]:
    """``model`` ``height`` times as tall and ``width`` times as broad; returns the model and its rest pose.

    Every joint offset and part length scales by ``height``; part widths
    (``a1``, ``a3``) and the horizontal proportions (hip and clavicle
    spacing) by ``height × width``; bending curvature by ``1 / height``. The
    rest pose has the feet on the floor.

    Examples
    --------
    >>> m = BodyModel.default(rings=6, segments=8)
    >>> big, rest = scaled_body(m, 1.1)
    >>> h = lambda model, x: float(np.ptp(model.mesh(x).vertices[:, 1]))
    >>> round(h(big, rest) / h(m, m.rest_pose()), 3)
    1.1
    """
    if not (height > 0 and width > 0):
        raise ValueError(f"height and width scales must be > 0, got {height}, {width}")
    across = height * width
    parts = []
    for p in model.parts:
        a1, a2, a3, e1, e2, tx, tz, bend, direction = p.shape
        parts.append(replace(p, offset=tuple(height * v for v in p.offset),
                             center=tuple(height * v for v in p.center),
                             shape=(a1 * across, a2 * height, a3 * across, e1, e2, tx, tz,
                                    bend / height, direction)))
    scaled = BodyModel(tuple(parts), model.rings, model.segments, model.estimated.copy())
    x = scaled.rest_pose()
    lo, hi = scaled.limits
    for k, (name, default, *_) in enumerate(PROPORTIONS):
        i = scaled.proportion_slice.start + k
        x[i] = np.clip(default * (height if name.endswith("_y") else across), lo[i], hi[i])
    x[scaled.index["root_ty"]] -= scaled.mesh(x).vertices[:, 1].min()
    return scaled, x


def stature(mask: np.ndarray, camera: Camera) -> tuple[float, np.ndarray] | None:
    """Height (m) of the silhouette's head point above its foot point on the floor, and that floor point.

    None when the mask is empty or its foot is at or above the horizon.
    """
    points = head_foot(mask)
    if points is None:
        return None
    head, foot = points
    rays = np.column_stack([(np.array([head, foot]) - [camera.cx, camera.cy]) / [camera.fx, camera.fy],
                            np.ones(2)]) @ camera.R                      # world directions
    c = camera.center
    if rays[1, 1] >= -1e-9:
        return None
    ground = c + (-c[1] / rays[1, 1]) * rays[1]
    # ground + t·up ≈ c + s·head ray, least squares in (t, s)
    A = np.column_stack([[0.0, 1.0, 0.0], -rays[0]])
    t, _ = np.linalg.lstsq(A, c - ground, rcond=None)[0]
    return float(t), ground


@dataclass(frozen=True)
class BodySize:
    """How much taller and broader than the model the person is, from ``frames`` frames."""

    height_scale: float
    width_scale: float
    height_m: float          #: the scaled model's stature at rest
    frames: int
    height_spread: float     #: interquartile range of the per-frame height scales

    def to_dict(self) -> dict:
        return {"height_scale": self.height_scale, "width_scale": self.width_scale,
                "height_m": self.height_m, "frames": self.frames, "height_spread": self.height_spread}


def _placed(model: BodyModel, params, camera: Camera, ground: np.ndarray) -> np.ndarray | None:
    """``params`` moved on the floor so that its rendered foot point back-projects to
    ``ground``, feet down."""
    x = np.array(params, dtype=np.float64)
    x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()
    for _ in range(2):                        # the foot point moves a little with the body: twice
        measured = stature(render_silhouette(model, x, camera), camera)
        if measured is None:
            return None
        x[model.index["root_tx"]] += ground[0] - measured[1][0]
        x[model.index["root_tz"]] += ground[2] - measured[1][2]
    return x


def estimate_body_size(model: BodyModel, camera: Camera, masks, poses, *,
                       height_scale: float | None = None) -> BodySize:
    """The person's height and width scales against ``model`` from silhouettes and poses of several frames.

    Parameters
    ----------
    model : BodyModel
        The body the poses are for.
    camera : Camera
        Calibrated to the floor ``y = 0``.
    masks : sequence of bool (H, W)
        The person's silhouettes.
    poses : sequence of (P,) arrays
        An estimate of the pose in each frame (e.g. the tracker's fits); only
        the joint angles and heading matter, the root is moved to the
        observed feet.
    height_scale : float, optional
        Take the height as known (e.g. a camera self-calibrated from this
        person with an assumed stature, which fixes it): only the width is measured.

    Returns
    -------
    BodySize

    Raises
    ------
    ValueError
        No frame where both the silhouette and the model stand on the floor in view.
    """
    heights, kept = [], []
    for mask, x in zip(masks, poses):
        seen = stature(mask, camera)
        if seen is None or seen[0] <= 0:
            continue
        placed = _placed(model, x, camera, seen[1])
        own = None if placed is None else stature(render_silhouette(model, placed, camera), camera)
        if own is None or own[0] <= 0:
            continue
        heights.append(seen[0] / own[0])
        kept.append((mask, placed))
    if not heights:
        raise ValueError("no frame where the silhouette and the model both stand on the floor in view")
    s = float(np.median(heights)) if height_scale is None else float(height_scale)
    big, rest = scaled_body(model, s)
    widths = []
    shape = big.shape_slice, big.proportion_slice
    for mask, x in kept:
        y = x.copy()
        y[shape[0]], y[shape[1]] = rest[shape[0]], rest[shape[1]]
        seen = stature(mask, camera)
        y = _placed(big, y, camera, seen[1])
        if y is None:
            continue
        area = render_silhouette(big, y, camera).sum()
        if area:
            widths.append(mask.sum() / area)
    w = float(np.median(widths)) if widths else 1.0
    q1, q3 = np.percentile(heights, [25, 75])
    return BodySize(s, w, float(np.ptp(big.mesh(rest).vertices[:, 1])), len(heights), float(q3 - q1))
