"""A source of frames with a known answer from captured human motion, in 1 or 4 views.

:class:`MocapSource` plays a DeepMimic clip (:mod:`.clips`) retargeted onto a
subject (:mod:`.retarget`) who is another person than the tracker's default
model: :func:`~silpose.data.another_body`, then, per clip, taller or shorter
by up to 5 % and with parts up to 10 % wider or narrower
(:func:`subject_body`). It presents what :class:`~silpose.tracking.demo.DemoSource`
does (``name``, ``fps``, ``size``, ``camera``, ``background``, ``model``,
``truth``, ``truth_joints``, ``frame``, ``len``, iteration), so the tracker
logs ``/ground_truth`` for it, and ``cameras``, ``backgrounds`` and ``views``
for its calibrated ring (:func:`.scene.ring_cameras`, centred on the
subject's path and wide enough that every view sees the whole motion).

Each frame is the shaded subject (:func:`~silpose.engine.draw_model`) over a
photographed room (:func:`.scene.photo_room`) with its soft shadow on the
floor, a slow change of illumination (±12 % over 7 s) and, in some clips, a
ball rolling past, then blurred and noisy (:func:`~silpose.tracking.demo.sensor`).
The silhouettes are left to the tracker's own extraction. Looping clips play
for any number of frames, the root carried forward cycle after cycle.
Everything is a function of ``(clip, seed, index)``.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from functools import lru_cache
from typing import Iterator

import numpy as np

from silpose.data import another_body
from silpose.engine import BodyModel, draw_model
from silpose.engine import superquadric as sq
from silpose.errors import UserError

from ..demo import sensor
from ..sources import Frame, _Range
from .clips import Clip, forward_kinematics, load_clip
from .retarget import Retarget, retarget
from .scene import cast_shadow, draw_ball, floor_mask, photo_room, ring_cameras

__all__ = ["MocapSource", "subject_body"]

#: Clips with a second moving object (a ball rolling past behind or in front of the subject).
BALL_CLIPS = frozenset({"walk", "jump", "punch", "dance_b", "cartwheel"})
_ILLUMINATION = (0.12, 7.0)           # relative amplitude, period (s)
_BALL_RADIUS, _BALL_SPEED = 0.22, 0.7  # m, m/s
_ROOM_MARGIN = 2.5                    # walls this far beyond the capture area


def subject_body(seed: int) -> tuple[BodyModel, np.ndarray]:
    """:func:`~silpose.data.another_body` ``(seed)``, then 5 % taller or shorter and 10 % wider or narrower.

    The height scales every joint offset, part centre and length (and the
    proportions); the widths scale the parts' two cross-section semi-axes.
    Returns the model and its rest pose, feet on the floor.
    """
    model, x = another_body(seed)
    rng = np.random.default_rng([seed, 13])
    h, w = 1 + rng.uniform(-0.05, 0.05), 1 + rng.uniform(-0.10, 0.10)
    parts = tuple(dataclasses.replace(p, offset=tuple(h * np.asarray(p.offset)),
                                      center=tuple(h * np.asarray(p.center))) for p in model.parts)
    scaled = BodyModel(parts, model.rings, model.segments)
    shape = x[model.shape_slice].reshape(-1, 9).copy()
    shape[:, [0, 2]] *= w
    shape[:, 1] *= h
    x[model.shape_slice] = np.clip(shape, sq.SHAPE_LOWER, sq.SHAPE_UPPER).ravel()
    x[model.proportion_slice] *= h
    x = scaled.check(x, clip=True)
    x[scaled.index["root_ty"]] -= scaled.mesh(x).vertices[:, 1].min()
    return scaled, x


def _heading(R: np.ndarray) -> float:
    """Angle about y of the frame's forward (z) axis, as ``root_ry`` measures it."""
    return math.atan2(R[0, 2], R[2, 2])


@lru_cache(maxsize=16)
def _retargeted(name: str, seed: int):
    """The clip, its subject and one cycle retargeted, on the floor; cached per process."""
    clip = load_clip(name)
    model, rest = subject_body(zlib.crc32(name.encode()) ^ seed)
    R, o = forward_kinematics(clip.frames)
    fit = retarget(model, rest, R[: clip.period], o[: clip.period])
    lowest = min(model.mesh(x).vertices[:, 1].min() for x in fit.params)
    fit.params[:, model.index["root_ty"]] -= lowest                # the lowest the feet go is the floor
    s = fit.scale
    cycle = (_heading(R[-1, 0]) - _heading(R[0, 0]), s * o[0, 0] * [1, 0, 1], s * o[-1, 0] * [1, 0, 1])
    return clip, model, fit, cycle


class MocapSource:
    """A captured motion clip, retargeted, rendered in ``views`` calibrated views.

    Parameters
    ----------
    clip : str
        A clip of :func:`~silpose.tracking.mocap.clips.clip_names` (``walk``, ``run``, ...).
    views : int
        Cameras in the ring (1 or 4 like HumanEva-II; any number works).
    frames, start : int
        Frames to play (default: the clip's own length; looping clips play
        any number) and the first.
    width, height, seed
        Image size; ``seed`` varies the subject and the noise.

    Attributes
    ----------
    cameras, backgrounds : list
        Every view's camera and empty room; ``camera`` and ``background`` are
        the first view's.
    retarget : Retarget
        How well the subject follows the clip (:meth:`Retarget.report`).
    """

    def __init__(self, clip: str, views: int = 1, *, frames: int | None = None, start: int = 0,
                 width: int = 640, height: int = 480, seed: int = 0):
        if not isinstance(views, int) or views < 1:
            raise UserError(f"views must be a whole number >= 1, got {views!r}", param="views")
        self.clip, self.model, self.retarget, self._cycle = _retargeted(clip, int(seed))
        total = None if self.clip.loop else len(self.clip.frames)
        self._range = _Range(start, len(self.clip.frames) if frames is None else frames)
        if total is not None and start >= total:
            raise self._range.beyond_end(f"clip {clip}", total)
        self._count = self._range.count(total)
        self.name, self.fps, self.views, self.seed = f"mocap:{clip}", self.clip.fps, views, int(seed)
        self.size = (int(width), int(height))
        self.ball = clip in BALL_CLIPS
        self._place(width, height)

    # ------------------------------------------------------------------ the capture volume
    def _place(self, width: int, height: int) -> None:
        """Centre the ring on the subject's path, size it and open the lenses to see it all."""
        idx = range(self._range.start, self._range.start + self._count, max(1, self._count // 20))
        pts = np.concatenate([self.model.mesh(self.truth(i)).vertices[::7] for i in idx])
        lo, hi = pts[:, [0, 2]].min(0), pts[:, [0, 2]].max(0)
        self.centre = tuple((lo + hi) / 2)
        self.half_size = max(2.0, float((hi - lo).max()) / 2 + 1.0)
        fov = 30.0
        for cam in ring_cameras(self.views, self.centre, half_size=self.half_size, width=width, height=height):
            pc = pts @ cam.R.T + cam.t
            tan_y = max(np.abs(pc[:, 1] / pc[:, 2]).max(), np.abs(pc[:, 0] / pc[:, 2]).max() * height / width)
            fov = max(fov, 2 * math.degrees(math.atan(1.1 * tan_y)))
        self.cameras = ring_cameras(self.views, self.centre, half_size=self.half_size, fov_y_deg=min(fov, 120.0),
                                    width=width, height=height)
        self.camera = self.cameras[0]
        room = self.half_size + _ROOM_MARGIN
        self.backgrounds = [photo_room(c, self.centre, room) for c in self.cameras]
        for b in self.backgrounds:
            b.flags.writeable = False
        self.background = self.backgrounds[0]
        self._floors = [floor_mask(c, self.centre, room) for c in self.cameras]

    # ------------------------------------------------------------------ the truth
    def __len__(self) -> int:
        return self._count

    def truth(self, index: int) -> np.ndarray:
        """The true parameter vector at frame ``index`` (the default model's layout, the subject's shape)."""
        period = self.clip.period
        cycles, k = divmod(index, period) if self.clip.loop else (0, min(index, period - 1))
        x = self.retarget.params[k].copy()
        turn, start, end = self._cycle
        c, s = math.cos(turn), math.sin(turn)
        Q = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        ry = self.model.index["root_ry"]
        for _ in range(cycles):                                    # carry the root forward a cycle
            x[:3] = Q @ (x[:3] - start) + end
            x[ry] += turn
        x[ry] = math.remainder(x[ry], 2 * math.pi) if abs(x[ry]) > 2 * math.pi else x[ry]
        return x

    def truth_joints(self, index: int) -> np.ndarray:
        """(J, 3) true world joint positions at frame ``index`` (rows: ``model.joint_names``)."""
        return self.model.joint_positions(self.truth(index))

    # ------------------------------------------------------------------ the frames
    def _ball_at(self, t: float) -> np.ndarray:
        """The ball rolls back and forth along a line 0.8 m beyond the capture area's far side."""
        span = 2 * self.half_size
        u = (_BALL_SPEED * t) % (2 * span)
        u = u if u < span else 2 * span - u
        return np.array([self.centre[0] - self.half_size + u, _BALL_RADIUS, self.centre[1] - self.half_size - 0.8])

    def frame(self, index: int, view: int = 0) -> Frame:
        """Frame ``index`` as view ``view`` sees it."""
        rng = np.random.default_rng([self.seed, 17, index, view])
        cam, t, x = self.cameras[view], index / self.fps, self.truth(index)
        image = cast_shadow(self.backgrounds[view], self.model, x, cam, self._floors[view])
        ball_first = False
        if self.ball:
            ball = self._ball_at(t)
            ball_first = cam.project(ball[None]).depth[0] > cam.project(x[None, :3]).depth[0]
            if ball_first:
                draw_ball(image, cam, ball, _BALL_RADIUS)
        image = draw_model(self.model, x, cam, background=np.clip(np.rint(image), 0, 255).astype(np.uint8))
        if self.ball and not ball_first:
            image = draw_ball(image, cam, ball, _BALL_RADIUS)
        amplitude, period = _ILLUMINATION
        return Frame(index, t, sensor(image, 1 + amplitude * math.sin(2 * math.pi * t / period), rng))

    def frames(self, index: int) -> list[Frame]:
        """Frame ``index`` in every view."""
        return [self.frame(index, v) for v in range(self.views)]

    def __iter__(self) -> Iterator[Frame]:
        """Frames in order; with several views each holds every view's image (``Frame.views``)."""
        for index in range(self._range.start, self._range.start + self._count):
            if self.views == 1:
                yield self.frame(index)
            else:
                images = tuple(f.image for f in self.frames(index))
                yield Frame(index, index / self.fps, images[0], images)
