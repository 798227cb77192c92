"""Several synchronised, calibrated videos played as one multi-view source.

:func:`open_views` opens one source per view (a video file or a folder of
images), pairs each with its camera from a calibration file
(:func:`silpose.engine.calibration.load_calibration`, matched by name or by
order), undoes its lens distortion with remap tables built once
(:class:`~silpose.engine.calibration.Undistorter`) and plays them in step by
frame index, each view shifted by its own frame offset. Its frames hold every
view's image (:attr:`Frame.views <silpose.tracking.sources.Frame.views>`); the
tracker fits one pose to all of them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator, Sequence

from silpose.engine.calibration import CalibratedView, Undistorter, align_world, load_calibration, match_views
from silpose.errors import UserError

from .sources import Frame, open_source

__all__ = ["SyncedSource", "open_views"]


class SyncedSource:
    """Single-view sources played together: frame ``k`` of the run is frame ``k`` of the
    first view and the matching frame of each other view (its offset applied when opened).

    Attributes: ``name``, ``fps`` and ``size`` (the first view's), ``sizes``,
    ``cameras`` and ``view_names`` (one per view), and ``len()`` where every view
    knows its length (the shortest).
    """

    def __init__(self, sources: Sequence, views: Sequence[CalibratedView]):
        if len(sources) != len(views):
            raise ValueError(f"{len(sources)} sources for {len(views)} views")
        self.sources = list(sources)
        self.view_names = [v.name for v in views]
        self.cameras = [v.camera for v in views]
        self._undistort = [Undistorter(v) for v in views]
        self.name = "+".join(getattr(s, "name", "?") for s in self.sources)
        self.fps = self.sources[0].fps
        self.sizes = [tuple(s.size) for s in self.sources]
        self.size = self.sizes[0]
        for name, cam, size in zip(self.view_names, self.cameras, self.sizes):
            if (cam.width, cam.height) != size:
                raise UserError(f"view {name!r}: the calibration is {cam.width}x{cam.height}, "
                                f"its frames {size[0]}x{size[1]}", param="calibration")

    def __len__(self) -> int:
        return min(len(s) for s in self.sources)

    def __iter__(self) -> Iterator[Frame]:
        for frames in zip(*self.sources):
            images = tuple(undo(f.image) for undo, f in zip(self._undistort, frames))
            first = frames[0]
            yield Frame(first.index, first.time_s, images[0], views=images)


def open_views(paths: Sequence, calibration, *, start: int = 0, frames: int | None = None,
               offsets: Sequence[int] | None = None, up="y", floor: float = 0.0,
               unit: float = 1.0) -> SyncedSource:
    """Open several videos (or image folders) as one calibrated multi-view source.

    Parameters
    ----------
    paths
        One video file or image folder per view.
    calibration
        A calibration file (TOML of anipose/Pose2Sim, OpenCV YAML/JSON, or a
        list of camera JSONs) or a list of
        :class:`~silpose.engine.calibration.CalibratedView`. Cameras are
        matched to the paths by name (the file stem contains the camera's
        name), else by order.
    start, frames
        The run's first frame (of the first view) and how many.
    offsets
        Per view, the frame index in its video of the first view's frame 0
        (default all 0): view ``v`` is read from ``start + offsets[v]``.
    up, floor, unit
        The calibration world's up axis, floor height and metres per unit
        (:func:`~silpose.engine.calibration.align_world`).

    Raises
    ------
    UserError
        No path, a count of offsets that is not the views', a negative start
        after an offset, or what opening a source or the calibration raises.

    Examples
    --------
    >>> import os, tempfile, cv2, numpy as np
    >>> from silpose.engine import Camera, save_calibration
    >>> from silpose.engine.calibration import CalibratedView
    >>> tmp = tempfile.mkdtemp()
    >>> for name in ("left", "right"):
    ...     os.mkdir(os.path.join(tmp, name))
    ...     for k in range(3):
    ...         _ = cv2.imwrite(os.path.join(tmp, name, f"{k}.png"), np.full((48, 64, 3), k, np.uint8))
    >>> cams = [CalibratedView(n, Camera.look_at((x, 1, 3), (0, 1, 0), width=64, height=48))
    ...         for n, x in (("left", -1), ("right", 1))]
    >>> save_calibration(os.path.join(tmp, "calib.toml"), cams)
    >>> src = open_views([os.path.join(tmp, "right"), os.path.join(tmp, "left")],
    ...                  os.path.join(tmp, "calib.toml"), offsets=[1, 0])
    >>> src.view_names, len(src), [int(v[0, 0, 0]) for v in next(iter(src)).views]
    (['right', 'left'], 2, [1, 0])
    """
    if not paths:
        raise UserError("no video given", param="paths")
    offsets = [0] * len(paths) if offsets is None else [int(o) for o in offsets]
    if len(offsets) != len(paths):
        raise UserError(f"{len(offsets)} offsets for {len(paths)} views", param="offsets")
    views = calibration if isinstance(calibration, (list, tuple)) else load_calibration(calibration)
    views = match_views(views, [Path(os.fspath(p)).stem for p in paths])
    views = align_world(views, up, floor=floor, unit=unit)
    sources = []
    for path, offset in zip(paths, offsets):
        if start + offset < 0:
            raise UserError(f"offset {offset} puts {path}'s first frame before its start", param="offsets")
        sources.append(open_source(path, start=start + offset, frames=frames))
    return SyncedSource(sources, views)
