"""The built-in demo: a synthetic person walking and turning in a textured room.

A sequence with a known answer, for trying the tracker without a camera and for
measuring it. The walker is a :class:`~silpose.engine.BodyModel` whose joint
parameters ``x_a`` follow a procedural gait (phase-shifted sinusoids at the
hips, knees, ankles, shoulders and elbows, a slight torso twist and bob) while
its root moves along an ellipse on the floor, heading along the path, so it
starts side-on and slowly turns. The walker is deliberately *not* the tracker's
model: its shape ``x_d`` (part widths, lengths, superquadric exponents) and
proportions ``x_i`` are perturbed (:func:`~silpose.data.another_body`), and it is meshed more finely, so a fit
cannot be exact, as with a real person (Sminchisescu & Telea 2002, sec. 2.1:
only ``x_a`` is estimated, ``x_d`` and ``x_i`` stay fixed).

Each frame is the flat-shaded walker (:func:`~silpose.engine.draw_model`) over
a fixed background (a floor of tiles and a striped, mottled wall, seen through
the demo camera), a tiny global illumination flicker, a slight blur and
Gaussian sensor noise, so that the background subtraction of sec. 2.2 has
something to do. Everything is a function of ``(seed, index)``: frames can be
read in any order and come out the same every time.
"""

from __future__ import annotations

import math
from typing import Iterator

import cv2
import numpy as np

from silpose.engine import BodyModel, Camera, draw_model
from silpose.data import another_body

from silpose.errors import UserError

from .sources import Frame, _Range

__all__ = ["DEMO_FPS", "DEMO_FRAMES", "DemoSource", "demo_camera", "demo_cameras", "sensor"]

#: Frame rate of the demo, frames per second.
DEMO_FPS = 25.0
#: Number of frames of the demo when ``frames`` is not given (10 s).
DEMO_FRAMES = 250

D = math.pi / 180
_PATH_PERIOD_S = 20.0              # one lap of the ellipse
_PATH_RADII = (1.3, 0.8)           # metres along x and z
_PATH_CENTRE_Z = -0.3
_GAIT_HZ = 0.8                     # strides per second
_NOISE_SIGMA = 3.0                 # sensor noise, grey levels
_BLUR_SIGMA = 0.7                  # pixels
_FLICKER = 0.02                    # relative amplitude of the illumination flicker


def demo_camera(width: int = 640, height: int = 480) -> Camera:
    """The demo's camera: 1.1 m high, 5 m in front of the origin, 50° vertical field of view."""
    return Camera.look_at((0.0, 1.1, 5.0), (0.0, 0.9, 0.0), width=width, height=height, fov_y_deg=50)


def demo_cameras(views: int, width: int = 640, height: int = 480) -> list[Camera]:
    """``views`` calibrated cameras around the walker's path: the first is
    :func:`demo_camera`, the others stand at equal angles on the circle its eye
    makes about the path's centre, at the same height, looking as it does.

    Examples
    --------
    >>> cams = demo_cameras(4)
    >>> [tuple(round(float(v), 1) for v in c.center) for c in cams]
    [(0.0, 1.1, 5.0), (5.3, 1.1, -0.3), (0.0, 1.1, -5.6), (-5.3, 1.1, -0.3)]
    """
    first = demo_camera(width, height)
    centre = np.array([0.0, 0.0, _PATH_CENTRE_Z])
    eye, target = first.center, np.array([0.0, 0.9, 0.0])
    cams = [first]
    for k in range(1, views):
        a = 2 * math.pi * k / views
        turn = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        cams.append(Camera.look_at(centre + turn @ (eye - centre), centre + turn @ (target - centre),
                                   width=width, height=height, fov_y_deg=50))
    return cams


def _gait(model: BodyModel, rest: np.ndarray, t: float) -> np.ndarray:
    """The walker's parameters at time ``t`` (s): procedural gait along the elliptic path."""
    w = 2 * math.pi / _PATH_PERIOD_S
    ax, az = _PATH_RADII
    phi = 2 * math.pi * _GAIT_HZ * t
    # facing the velocity; unwrapped from 90° (side-on, walking to +x) so that it turns smoothly
    # for the first 7/8 of a lap, then back by one turn to stay within root_ry's limits
    heading = math.pi / 2 + (math.atan2(math.cos(w * t) * ax, -math.sin(w * t) * az) - math.pi / 2) % (2 * math.pi)
    heading -= 2 * math.pi if heading > 2 * math.pi else 0.0
    knee = lambda p: 5 * D + 35 * D * ((1 + math.cos(p)) / 2) ** 2            # noqa: E731  flexed in swing
    angles = {
        "root_tx": ax * math.sin(w * t),
        "root_tz": _PATH_CENTRE_Z + az * math.cos(w * t),
        "root_ty": rest[model.index["root_ty"]] + 0.015 * math.cos(2 * phi),
        "root_ry": heading,
        "lumbar_y": 6 * D * math.sin(phi), "lumbar_x": 4 * D,
        "l_hip_x": 20 * D * math.sin(phi), "r_hip_x": 20 * D * math.sin(phi + math.pi),
        "l_knee": knee(phi), "r_knee": knee(phi + math.pi),
        "l_ankle": 8 * D * math.sin(phi - 0.8), "r_ankle": 8 * D * math.sin(phi + math.pi - 0.8),
        "l_shoulder_x": 18 * D * math.sin(phi + math.pi), "r_shoulder_x": 18 * D * math.sin(phi),
        "l_elbow": 20 * D + 12 * D * math.sin(phi + math.pi), "r_elbow": 20 * D + 12 * D * math.sin(phi),
        "neck_y": -5 * D * math.sin(phi),
    }
    return model.pose(rest, **angles)


def sensor(image: np.ndarray, gain: float, rng: np.random.Generator) -> np.ndarray:
    """What a camera makes of a rendered ``image``: the illumination ``gain``, a slight blur,
    Gaussian noise, rounded to uint8 (shared with :mod:`silpose.tracking.mocap`)."""
    blurred = cv2.GaussianBlur(image.astype(np.float32) * gain, (0, 0), _BLUR_SIGMA)
    noisy = blurred + rng.normal(0.0, _NOISE_SIGMA, blurred.shape).astype(np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth noise in [0, 1]: a coarse random grid, bicubically upsampled."""
    grid = rng.random((cells, max(2, round(cells * shape[1] / shape[0])))).astype(np.float32)
    return np.clip(cv2.resize(grid, shape[::-1], interpolation=cv2.INTER_CUBIC), 0, 1)


def _room(camera: Camera, seed: int) -> np.ndarray:
    """The background: a tiled floor (y = 0) and striped, mottled walls, BGR uint8.

    The walls stand at z = -4 (the one the first camera faces), x = ±6 and
    z = 8, so that cameras around the path see a room too; each is seen from
    inside the room only.

    Violet, a hue that none of :func:`draw_model`'s part colours (blues, greens,
    yellows, oranges) has, so that no part reads as a shadow of the background.
    """
    rng = np.random.default_rng([seed, 2])
    h, w = camera.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u, float)], -1)
    rays = rays @ camera.R                                       # camera → world directions (R^T d)
    c = camera.center
    s_floor = np.where(rays[..., 1] < -1e-9, -c[1] / np.minimum(rays[..., 1], -1e-9), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        # a wall is seen from inside the room only (rays leaving its centre), so that a camera
        # standing beyond one looks through it
        hits = [np.where((rays[..., a] * (w - mid) > 0) & (rays[..., a] * (w - c[a]) > 0),
                         (w - c[a]) / rays[..., a], np.inf)
                for a, w, mid in ((2, -4.0, 2.0), (0, -6.0, 0.0), (0, 6.0, 0.0), (2, 8.0, 2.0))]
    s_wall = np.minimum.reduce(hits)
    floor = s_floor < s_wall
    s = np.where(floor, s_floor, s_wall)[..., None]
    p = c + s * rays                                             # world point seen by each pixel
    along = np.where(np.minimum(hits[1], hits[2]) < np.minimum(hits[0], hits[3]), p[..., 2], p[..., 0])
    mottle = _value_noise(rng, (h, w), 12)[..., None]
    fine = _value_noise(rng, (h, w), 60)[..., None]
    tiles = ((np.floor(p[..., 0] / 0.5) + np.floor(p[..., 2] / 0.5)) % 2)[..., None]
    floor_bgr = np.array([150, 105, 145]) + tiles * np.array([35, 25, 35]) + 30 * (fine - 0.5)
    stripes = (0.5 + 0.5 * np.sin(2 * math.pi * along / 0.3))[..., None]
    wall_bgr = np.array([175, 75, 160]) + stripes * np.array([30, 15, 25]) + 40 * (mottle - 0.5)
    image = np.where(floor[..., None], floor_bgr, wall_bgr)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


class DemoSource:
    """The built-in demo sequence; iterate it for :class:`~silpose.tracking.sources.Frame` s.

    Parameters
    ----------
    frames : int, optional
        Number of frames (default :data:`DEMO_FRAMES`); the walk goes on for
        any number, one lap of its path every 20 s.
    width, height : int
        Image size.
    seed : int
        Chooses the walker's shape, the background and the noise.
    start : int
        Index of the first frame.
    views : int
        Calibrated cameras around the path (:func:`demo_cameras`); with more
        than one, each frame holds every view's image (``Frame.views``).

    Attributes
    ----------
    camera, cameras : Camera, list of Camera
        The first view's camera (:func:`demo_camera`) and every view's.
    background, backgrounds : ndarray, uint8 (H, W, 3), and a list of them
        The clean background of the first view and of every view, the same
        behind every frame.
    model : BodyModel
        The walker's own model (finer mesh; its ``x_d`` and ``x_i`` are in
        :meth:`truth`).
    """

    name = "demo"
    fps = DEMO_FPS

    def __init__(self, frames: int | None = None, width: int = 640, height: int = 480,
                 seed: int = 0, *, start: int = 0, views: int = 1):
        self._range = _Range(start, DEMO_FRAMES if frames is None else frames)
        if not isinstance(views, int) or views < 1:
            raise UserError(f"views must be a whole number >= 1, got {views!r}", param="views")
        self.size = (int(width), int(height))
        self.seed = int(seed)
        self.cameras = demo_cameras(views, width, height)
        self.camera = self.cameras[0]
        self.model, self._rest = another_body(self.seed)
        self.backgrounds = [_room(cam, self.seed) for cam in self.cameras]
        for b in self.backgrounds:
            b.flags.writeable = False
        self.background = self.backgrounds[0]

    def __len__(self) -> int:
        return self._range.frames

    def __iter__(self) -> Iterator[Frame]:
        for index in range(self._range.start, self._range.start + self._range.frames):
            yield self.frame(index)

    def truth(self, index: int) -> np.ndarray:
        """The true parameter vector at frame ``index``, in the default model's layout.

        Its joint parameters are the walk; its shape and proportions are the
        walker's own, which the tracker's model does not share.
        """
        return _gait(self.model, self._rest, index / self.fps)

    def truth_joints(self, index: int) -> np.ndarray:
        """(J, 3) true world joint positions at frame ``index`` (rows: ``model.joint_names``)."""
        return self.model.joint_positions(self.truth(index))

    def frame(self, index: int) -> Frame:
        """Frame ``index``: the shaded walker over the background, flicker, blur and noise,
        in every view."""
        t = index / self.fps
        gain = 1 + _FLICKER * math.sin(2 * math.pi * 0.7 * t) * math.sin(2 * math.pi * 0.13 * t + 1)
        x = self.truth(index)
        images = []
        for v, (cam, background) in enumerate(zip(self.cameras, self.backgrounds)):
            rng = np.random.default_rng([self.seed, 3, index] + ([v] if v else []))
            images.append(sensor(draw_model(self.model, x, cam, background=background), gain, rng))
        return Frame(index, t, images[0], tuple(images) if len(images) > 1 else ())
