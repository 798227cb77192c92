"""Self-calibration from a walking person: camera height, tilt, roll and focal length.

An uncalibrated fixed camera that watches someone walk sees, in every frame, a
roughly vertical segment from the feet (on the floor) to the top of the head
(``H`` above it). Lv, Zhao & Nevatia (2006) calibrate from exactly that: the
head–foot lines of all frames meet at the vertical vanishing point ``V``, and
the lines through two heads and through the two feet below them meet on the
horizon ``l`` (the heads move in a plane parallel to the floor). With square
pixels, no skew and the principal point ``p`` at the image centre,

    f² = |V − p| · dist(p, l),

the world's up direction in camera coordinates is ``K⁻¹ V`` normalised, which
gives the tilt and roll, and the person's assumed stature ``H`` fixes the
scale, i.e. the camera's height above the floor.

Choice made here: that closed form is only the starting point. It is then
refined by least squares over all frames jointly, the unknowns being the
camera (height, tilt, roll, focal length) and each frame's foot position on
the floor, the residuals the reprojection errors of the foot and head points
(scipy's ``least_squares`` with a soft-L1 loss, so a frame whose silhouette
is merged with another person's counts little). When the closed form is
degenerate (a level camera puts ``V`` at infinity; a walker who keeps one
depth puts the horizon there) the refinement starts from a small grid of
tilts and fields of view instead. The pose is not fitted jointly: the walker's
head bob and stride (a few centimetres against a stature of 1.7–1.8 m) are
treated as noise.

The world frame of the result: floor ``y = 0``, the camera at ``(0, height,
0)`` looking along ``−z`` (yaw 0), as :meth:`Camera.look_at` builds cameras.

References
----------
F. Lv, T. Zhao and R. Nevatia, "Camera calibration from video of a walking
human", IEEE TPAMI 28(9), 2006.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera

__all__ = ["SelfCalibration", "calibrate_from_walker", "head_foot"]

#: Stature assumed for the walker when none is given (metres): an adult's average.
AVERAGE_HEIGHT = 1.70
#: Field of view the focal length is weakly drawn to (it is unobservable for a level camera).
DEFAULT_FOV_Y_DEG = 55.0
#: Weight of that pull (per unit of log focal length, against head errors in pixels).
FOCAL_PRIOR_WEIGHT = 10.0
#: Roll is drawn to 0: a degree of it costs as much as this many degrees' worth of pixels.
ROLL_SIGMA_DEG = 1.0


def head_foot(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The silhouette's head (top) and foot (bottom) points ``(x, y)`` in pixels; None when empty.

    ``y`` is the top / bottom row; ``x`` is where the silhouette's axis crosses
    it: the least-squares line ``x = a + b y`` through every row's mean column,
    so that legs apart or an arm out move it little (Lv et al. take the
    blob's principal axis likewise).

    Examples
    --------
    >>> m = np.zeros((10, 6), bool); m[2:9, 2:4] = True
    >>> [[round(float(v), 3) for v in p] for p in head_foot(m)]
    [[2.5, 2.0], [2.5, 8.0]]
    """
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return None
    rows, inverse, counts = np.unique(ys, return_inverse=True, return_counts=True)
    centres = np.bincount(inverse, weights=xs) / counts
    top, bottom = float(rows[0]), float(rows[-1])
    if len(rows) < 2:
        return np.array([centres[0], top]), np.array([centres[0], bottom])
    b, a = np.polyfit(rows.astype(float), centres, 1)
    return np.array([a + b * top, top]), np.array([a + b * bottom, bottom])


@dataclass(frozen=True)
class SelfCalibration:
    """A camera found from a walker, and how well it explains the head and foot points."""

    camera: Camera
    height_m: float        #: camera centre above the floor
    tilt_deg: float        #: optical axis below the horizontal
    roll_deg: float
    focal_px: float
    rms_px: float          #: reprojection error of the head and foot points
    frames: int
    method: str            #: "vanishing points + refinement" or "grid + refinement"

    def to_dict(self) -> dict:
        return {"height_m": self.height_m, "tilt_deg": self.tilt_deg, "roll_deg": self.roll_deg,
                "focal_px": self.focal_px, "rms_px": self.rms_px, "frames": self.frames,
                "method": self.method}


def _rotation(tilt: float, roll: float) -> np.ndarray:
    """World → camera rotation of a camera yawed to look along −z, tilted down, rolled."""
    ct, st, cr, sr = math.cos(tilt), math.sin(tilt), math.cos(roll), math.sin(roll)
    level = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])        # looking along -z
    down = np.array([[1.0, 0, 0], [0, ct, -st], [0, st, ct]])          # about the camera x axis
    rolled = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
    return rolled @ down @ level


def _project(points: np.ndarray, R: np.ndarray, height: float, f: float, p: np.ndarray) -> np.ndarray:
    cam = (points - np.array([0.0, height, 0.0])) @ R.T
    z = np.maximum(cam[:, 2], 1e-6)
    return f * cam[:, :2] / z[:, None] + p


def _ground(pixels: np.ndarray, R: np.ndarray, height: float, f: float, p: np.ndarray) -> np.ndarray | None:
    """Floor points (x, z) seen at ``pixels``; None when a ray misses the floor."""
    rays = np.column_stack([(pixels - p) / f, np.ones(len(pixels))]) @ R        # R^T d
    if np.any(rays[:, 1] > -1e-6):
        return None
    s = height / -rays[:, 1]
    return np.column_stack([s * rays[:, 0], s * rays[:, 2]])


def _stature(heads, R, f, p, ground) -> np.ndarray:
    """Height above each foot point of the vertical's point nearest the head's ray (camera at 1 m)."""
    up = R @ np.array([0.0, 1.0, 0.0])
    out = []
    for h, (x, z) in zip(heads, ground):
        foot = R @ (np.array([x, 0.0, z]) - np.array([0.0, 1.0, 0.0]))
        ray = np.append((h - p) / f, 1.0)
        # foot + t up ≈ s ray: least squares in (t, s)
        A = np.column_stack([up, -ray])
        t, _ = np.linalg.lstsq(A, -foot, rcond=None)[0]
        out.append(t)
    return np.asarray(out)


def _closed_form(heads, feet, p, scale):
    """(tilt, roll, f) from the vertical vanishing point and the horizon; None when degenerate."""
    h = np.column_stack([(heads - p) / scale, np.ones(len(heads))])
    g = np.column_stack([(feet - p) / scale, np.ones(len(feet))])
    lines = np.cross(h, g)
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True) + 1e-12
    V = np.linalg.svd(lines)[2][-1]
    points = []
    for i, j in itertools.combinations(range(len(h)), 2):
        a = np.cross(np.cross(h[i], h[j]), np.cross(g[i], g[j]))
        if np.linalg.norm(a) > 1e-12:
            points.append(a / np.linalg.norm(a))
    if abs(V[2]) < 1e-9 or len(points) < 2:
        return None
    horizon = np.linalg.svd(np.asarray(points))[2][-1]
    v = V[:2] / V[2]
    normal = horizon[:2] / (np.linalg.norm(horizon[:2]) + 1e-12)
    offset = horizon[2] / (np.linalg.norm(horizon[:2]) + 1e-12)   # signed distance of p from l: offset
    along = float(v @ normal)                                    # V's signed distance along the normal
    if along * offset <= 0:                                      # V and p on the same side of l: noise
        return None
    f = math.sqrt(abs(along) * abs(offset)) * scale
    up = np.append(v * scale / f, 1.0) * math.copysign(1.0, V[2])
    up /= np.linalg.norm(up)
    if up[1] > 0:                       # camera y points down: the world's up has y < 0
        up = -up
    return math.asin(float(np.clip(-up[2], -1, 1))), math.atan2(up[0], -up[1]), f


def calibrate_from_walker(heads, feet, width: int, height: int, *,
                          person_height: float = AVERAGE_HEIGHT) -> SelfCalibration:
    """The camera that best explains a walker's head and foot points over several frames.

    Parameters
    ----------
    heads, feet : (K, 2) array_like
        Pixels of the top of the head and of the feet in K frames (:func:`head_foot`),
        at least 4, at different places on the floor.
    width, height : int
        Image size; the principal point is its centre, pixels square.
    person_height : float
        The walker's assumed stature, metres: sets the scale.

    Returns
    -------
    SelfCalibration

    Raises
    ------
    ValueError
        Fewer than 4 frames, or no camera looking down at the floor explains them.
    """
    from scipy.optimize import least_squares

    heads, feet = np.asarray(heads, float).reshape(-1, 2), np.asarray(feet, float).reshape(-1, 2)
    if len(heads) < 4 or len(heads) != len(feet):
        raise ValueError(f"heads and feet must pair up, at least 4 frames; got {len(heads)} and {len(feet)}")
    p = np.array([(width - 1) / 2, (height - 1) / 2])
    scale = float(max(width, height))
    closed = _closed_form(heads, feet, p, scale)
    starts = [closed] if closed is not None else []
    starts += [(math.radians(t), 0.0, 0.5 * height / math.tan(math.radians(fov) / 2))
               for t in (5, 20, 40) for fov in (30, 55, 80)]
    f0 = 0.5 * height / math.tan(math.radians(DEFAULT_FOV_Y_DEG) / 2)

    def residuals(x):
        """Head reprojection errors, the feet placed on the floor where their pixels look."""
        R, f = _rotation(x[1], x[2]), math.exp(x[3])
        ground = _ground(feet, R, x[0], f, p)
        if ground is None:
            return np.full(2 * len(heads) + 2, 1e3)
        head3 = np.column_stack([ground[:, 0], np.full(len(ground), person_height), ground[:, 1]])
        prior = np.array([FOCAL_PRIOR_WEIGHT * (x[3] - math.log(f0)), math.degrees(x[2]) / ROLL_SIGMA_DEG])
        return np.concatenate([(_project(head3, R, x[0], f, p) - heads).ravel(), prior])

    #: height, tilt (from slightly up to steeply down), roll, log focal length
    lower = np.array([1e-2, -0.2, -0.5, math.log(0.05 * f0)])
    upper = np.array([1e3, 1.5, 0.5, math.log(20 * f0)])
    best = None
    for k, (tilt, roll, f) in enumerate(starts):
        R = _rotation(tilt, roll)
        ground = _ground(feet, R, 1.0, f, p)
        if ground is None:
            continue
        statures = _stature(heads, R, f, p, ground)
        if not np.median(statures) > 0:
            continue
        x0 = np.clip([person_height / float(np.median(statures)), tilt, roll, math.log(f)],
                     lower + 1e-6, upper - 1e-6)
        sol = least_squares(residuals, x0, loss="soft_l1", f_scale=2.0, bounds=(lower, upper))
        if best is None or sol.cost < best[0].cost:
            best = (sol, "vanishing points + refinement" if closed is not None and k == 0
                    else "grid + refinement")
    if best is None:
        raise ValueError("no camera looking down at the floor explains the walker's head and foot points")
    sol, method = best
    cam_h, tilt, roll, f = float(sol.x[0]), float(sol.x[1]), float(sol.x[2]), math.exp(sol.x[3])
    R = _rotation(tilt, roll)
    t = -R @ np.array([0.0, cam_h, 0.0])
    camera = Camera(f, f, float(p[0]), float(p[1]), int(width), int(height), R, t)
    rms = float(np.sqrt(np.mean(sol.fun[:-2] ** 2)))
    return SelfCalibration(camera, cam_h, math.degrees(tilt), math.degrees(roll), f, rms, len(heads), method)
