"""Frame sources: a video file, a folder of images, or the built-in demo.

:func:`open_source` picks one from a path (or ``None`` for the demo) and checks
it at the door: a source that opens has at least one readable frame in the
requested range. Each source is an iterable of :class:`Frame` that can be
iterated more than once, with ``name``, ``fps``, ``size`` ``(width, height)``
and ``len()`` where the number of frames is known.

Frame times are ``index / fps`` for videos and folders, so a log's time axis
is the video's own. A folder of images plays at :data:`FOLDER_FPS` frames per
second unless ``fps`` is given.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from silpose.errors import UserError

__all__ = ["FOLDER_FPS", "IMAGE_SUFFIXES", "Frame", "FolderSource", "MaskSource", "VideoSource",
           "open_source"]

#: The most frames a range may name (a sequence's length must fit ``len()``).
MAX_FRAMES = 2**31 - 1
#: Frame rate of a folder of images when none is given.
FOLDER_FPS = 25.0
#: File name endings read from a folder of images (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pnm")


@dataclass(frozen=True)
class Frame:
    """One frame: index in the source, time in seconds, BGR uint8 image ``(H, W, 3)``.

    A multi-view source's frame also holds ``views``, every view's image in the
    order of the source's ``cameras``; ``image`` is then the first of them.
    """

    index: int
    time_s: float
    image: np.ndarray
    views: tuple = ()
    mask: np.ndarray | None = None   #: the user's silhouette of the subject (:class:`MaskSource`)

    @property
    def images(self) -> tuple:
        """Every view's image (one for a single-view source)."""
        return self.views or (self.image,)


def natural_key(name: str) -> list:
    """Sort key that orders ``frame2`` before ``frame10`` (digit runs compare as numbers)."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


class _Range:
    """The ``start``/``frames`` selection shared by the sources, checked at the door."""

    def __init__(self, start: int, frames: int | None):
        if not isinstance(start, int) or start < 0:
            raise UserError(f"start must be a whole number >= 0, got {start!r}", param="start")
        if frames is not None and (not isinstance(frames, int) or not 1 <= frames <= MAX_FRAMES):
            raise UserError(f"frames must be a whole number in 1..{MAX_FRAMES}, got {frames!r}", param="frames")
        if start > MAX_FRAMES:
            raise UserError(f"start must be at most {MAX_FRAMES}, got {start}", param="start")
        self.start, self.frames = start, frames

    def count(self, total: int | None) -> int | None:
        """Frames in the range given the source's total (``None``: unknown)."""
        if total is None:
            return self.frames
        left = total - self.start
        return left if self.frames is None else min(left, self.frames)

    def beyond_end(self, name: str, total: int | None) -> UserError:
        of = f" ({total} frames)" if total is not None else ""
        return UserError(f"start {self.start} is beyond the end of {name}{of}", param="start")


class VideoSource:
    """Frames of a video file, decoded with OpenCV's ``VideoCapture``.

    Seeks to ``start`` with ``CAP_PROP_POS_FRAMES`` where the backend lands on
    exactly that frame, else reads and drops the frames before it. ``len()``
    comes from the container's frame count, which some formats lack or
    estimate; iteration stops at the last frame that decodes.
    """

    def __init__(self, path: str | os.PathLike, *, start: int = 0, frames: int | None = None):
        import cv2

        self.path = Path(path)
        self.name = self.path.name
        self._range = _Range(start, frames)
        cap = self._open()
        try:
            ok, first = cap.read()
            if not ok:
                raise UserError(f"cannot read any frame from {self.path} (corrupt or unsupported video)")
            fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else FOLDER_FPS
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self._total = n if n > 0 else None
            self.size = (first.shape[1], first.shape[0])
            past_end = self._total is not None and start >= self._total
            if start and (past_end or not (self._seek(cap, start) and cap.grab())):
                raise self._range.beyond_end(self.name, self._total)
        finally:
            cap.release()

    def _open(self):
        import cv2

        # FFmpeg's own warnings ("moov atom not found") would clutter our one-line errors
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise UserError(f"cannot open video {self.path} (corrupt or unsupported format)")
        return cap

    @staticmethod
    def _seek(cap, index: int) -> bool:
        """Position ``cap`` before frame ``index``; False when the video ends earlier."""
        import cv2

        if cap.set(cv2.CAP_PROP_POS_FRAMES, index) and int(cap.get(cv2.CAP_PROP_POS_FRAMES)) == index:
            return True
        cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        return all(cap.grab() for _ in range(index))

    def __len__(self) -> int:
        n = self._range.count(self._total)
        if n is None:
            raise TypeError(f"the number of frames of {self.name} is unknown")
        return n

    def __iter__(self) -> Iterator[Frame]:
        start, limit = self._range.start, self._range.count(self._total)
        cap = self._open()
        try:
            if start and not self._seek(cap, start):
                return
            i = 0
            while limit is None or i < limit:
                ok, image = cap.read()
                if not ok:
                    if limit is not None and self._total is not None:  # the container promised more
                        import warnings

                        warnings.warn(f"video {self.name} claims {self._total} frames but ends after "
                                      f"{start + i}: read {i} of the {limit} frames asked for", stacklevel=2)
                    return
                yield Frame(start + i, (start + i) / self.fps, image)
                i += 1
        finally:
            cap.release()


class FolderSource:
    """Frames from the images of a folder, in natural order of their names.

    Every image must decode and have the size of the first; a grey image is
    read as BGR.
    """

    def __init__(self, path: str | os.PathLike, *, start: int = 0, frames: int | None = None,
                 fps: float = FOLDER_FPS):
        if not fps > 0:
            raise UserError(f"fps must be > 0, got {fps!r}")
        self.path = Path(path)
        self.name = self.path.name
        self.fps = float(fps)
        self._range = _Range(start, frames)
        entries = [p for p in self.path.iterdir() if p.is_file()]
        if not entries:
            raise UserError(f"folder {self.path} is empty")
        files = sorted((p for p in entries if p.suffix.lower() in IMAGE_SUFFIXES),
                       key=lambda p: natural_key(p.name))
        if not files:
            raise UserError(f"no images in folder {self.path} (looked for {', '.join(IMAGE_SUFFIXES)})")
        if start >= len(files):
            raise self._range.beyond_end(self.name, len(files))
        self.files = files[start:][: frames]
        first = self._read(self.files[0])
        self.size = (first.shape[1], first.shape[0])

    @staticmethod
    def _read(file: Path) -> np.ndarray:
        import cv2

        image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"cannot read image {file}")
        return image

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[Frame]:
        for k, file in enumerate(self.files):
            image = self._read(file)
            if (image.shape[1], image.shape[0]) != self.size:
                raise UserError(f"image {file} is {image.shape[1]}x{image.shape[0]}, "
                                f"the folder's first is {self.size[0]}x{self.size[1]}")
            index = self._range.start + k
            yield Frame(index, index / self.fps, image)


class MaskSource:
    """A source's frames, each with the user's mask of the subject from a folder of images.

    The masks pair with the frames by name where the source is a folder whose
    images have the masks' names (stems, any image suffix), else by order: the
    k-th mask (natural order of names) is frame k's, counted from the first
    frame of the video. A mask pixel is the subject where its value exceeds 127.
    Everything else (``name``, ``fps``, ``size``, ``len()``, a ``camera`` or
    ``truth`` it has) is the source's.

    Examples
    --------
    >>> import tempfile, cv2
    >>> from silpose.tracking.demo import DemoSource
    >>> folder = tempfile.mkdtemp()
    >>> for k in range(2):
    ...     _ = cv2.imwrite(f"{folder}/m{k}.png", np.full((48, 64), 255 * k, np.uint8))
    >>> frames = list(MaskSource(DemoSource(frames=2, width=64, height=48), folder))
    >>> [int(f.mask.sum()) for f in frames]
    [0, 3072]
    """

    def __init__(self, source, masks: str | os.PathLike):
        folder = Path(masks)
        if not folder.is_dir():
            raise UserError(f"masks must be a folder of images, got {folder}", param="masks")
        files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                       key=lambda p: natural_key(p.name))
        if not files:
            raise UserError(f"no mask images in folder {folder}", param="masks")
        self.source, self.folder = source, folder
        self.name, self.fps, self.size = source.name, source.fps, source.size
        by_stem = {p.stem: p for p in files}
        own = getattr(source, "files", None)
        if own is not None and all(f.stem in by_stem for f in own):
            start = source._range.start
            self._files = {start + k: by_stem[f.stem] for k, f in enumerate(own)}
        else:
            self._files = dict(enumerate(files))

    def __len__(self) -> int:
        return len(self.source)

    def __getattr__(self, name: str):
        if name == "source":                      # not set yet: no recursion
            raise AttributeError(name)
        return getattr(self.source, name)

    def __iter__(self) -> Iterator[Frame]:
        import cv2

        for frame in self.source:
            file = self._files.get(frame.index)
            if file is None:
                raise UserError(f"no mask for frame {frame.index} in {self.folder}", param="masks")
            mask = cv2.imread(str(file), cv2.IMREAD_GRAYSCALE)
            if mask is None:
                raise UserError(f"cannot read mask {file}", param="masks")
            if (mask.shape[1], mask.shape[0]) != tuple(self.size):
                raise UserError(f"mask {file} is {mask.shape[1]}x{mask.shape[0]}, the frames "
                                f"{self.size[0]}x{self.size[1]}", param="masks")
            yield Frame(frame.index, frame.time_s, frame.image, frame.views, mask > 127)


def open_source(path_or_none: str | os.PathLike | None, *, start: int = 0,
                frames: int | None = None, views: int = 1) -> Iterable[Frame]:
    """Open a video file, a folder of images, or (``None``) the built-in demo.

    Parameters
    ----------
    path_or_none
        A video file OpenCV decodes, a folder of images, or ``None``.
    start
        Index of the first frame to read.
    frames
        Read at most this many frames (``None``: to the end).
    views
        Cameras of the demo or a ``mocap:CLIP`` source
        (:class:`~silpose.tracking.mocap.MocapSource`).

    Returns
    -------
    An iterable of :class:`Frame` with ``name``, ``fps``, ``size`` and, where
    known, ``len()``.

    Raises
    ------
    UserError
        A missing path, a video that does not open or decode, an empty folder
        or one without images, ``start`` beyond the end; a one-line message.
    """
    if path_or_none is None:
        try:
            from .demo import DemoSource
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.demo":
                raise
            raise UserError("built-in demo not available") from None
        return DemoSource(start=start, frames=frames, views=views)
    if isinstance(path_or_none, str) and path_or_none.startswith("mocap:"):
        from .mocap import MocapSource

        return MocapSource(path_or_none.removeprefix("mocap:"), views, start=start, frames=frames)
    if views != 1:
        raise UserError(f"views is for the demo and mocap sources; a video or folder is one view "
                        f"(several take a calibration), got views={views}", param="views")
    path = Path(path_or_none)
    if not path.exists():
        raise UserError(f"no such file or folder: {path}")
    if path.is_dir():
        return FolderSource(path, start=start, frames=frames)
    return VideoSource(path, start=start, frames=frames)
