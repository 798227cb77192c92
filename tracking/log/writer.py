"""The run log's writer: :class:`RunLog`, one MCAP file per tracking run, frame by frame."""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import queue
import sys
import threading
from functools import partial
from importlib import metadata as _importlib_metadata
from typing import Callable

import numpy as np

from silpose.errors import UserError

from ..outputs import lock_output
from .encode import (annotations_message, calibration_message, image_message, scene_message,
                     transforms_message)
from .schema import (FIT_SCHEMA, IMAGE_KINDS, JSON_SCHEMAS, QUEUED_FRAMES, ChannelSpec, channel, view_topic,
                     FrameRecord, protobuf_classes)

__all__ = ["LogWriteError", "RunLog"]


class LogWriteError(UserError, RuntimeError):
    """The file system refused the run log (no space left, a file-size limit, an I/O
    error): a one-line :class:`UserError` that says how many frames the file holds."""


def _check_record(rec: FrameRecord) -> None:
    if not isinstance(rec.fit, dict):
        raise TypeError(f"frame {rec.index}: fit must be a dict, got {type(rec.fit).__name__}")
    missing = [k for k in FIT_SCHEMA["required"] if k not in rec.fit]
    if missing:
        raise ValueError(f"frame {rec.index}: fit lacks {', '.join(missing)}")
    if rec.fit["index"] != rec.index:
        raise ValueError(f"frame {rec.index}: fit['index'] is {rec.fit['index']}")
    if len(rec.fit["param_names"]) != len(rec.fit["params"]):
        raise ValueError(f"frame {rec.index}: {len(rec.fit['param_names'])} param names "
                         f"for {len(rec.fit['params'])} params")
    if rec.index < 0 or rec.time_s < 0:
        raise ValueError(f"frame {rec.index}: index and time_s must be >= 0")
    if len({v.name for v in rec.views}) < len(rec.views):
        raise ValueError(f"frame {rec.index}: views must have distinct names")
    for v in rec.views:
        if not v.name or "/" in v.name:
            raise ValueError(f"frame {rec.index}: view name {v.name!r} must be non-empty, without '/'")
        for name in ("image", "overlay"):
            _check_picture(rec.index, v.name, name, getattr(v, name))
        if v.silhouette is not None and (v.silhouette.dtype != bool or v.silhouette.ndim != 2):
            raise ValueError(f"frame {rec.index}: view {v.name!r}: silhouette must be a bool (H, W) mask")
    for p in rec.parts:
        if np.shape(p.pose) != (4, 4) or np.shape(p.semi_axes) != (3,) or len(p.colour) != 4:
            raise ValueError(f"frame {rec.index}: part {p.name!r} needs a 4x4 pose, 3 semi-axes, RGBA")
    names = {j.name for j in rec.joints}
    for j in rec.joints:
        if np.shape(j.pose) != (4, 4):
            raise ValueError(f"frame {rec.index}: joint {j.name!r} needs a 4x4 pose")
        if j.parent is not None and j.parent not in names:
            raise ValueError(f"frame {rec.index}: joint {j.name!r} has unknown parent {j.parent!r}")


def _check_picture(index: int, view: str, name: str, img) -> None:
    """A view's picture is BGR uint8 (H, W, 3), or None, or (until the writer draws it) a function."""
    if img is not None and not callable(img) and (
            not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3):
        raise ValueError(f"frame {index}: view {view!r}: {name} must be uint8 (H, W, 3), "
                         f"got {getattr(img, 'dtype', type(img).__name__)} {np.shape(img)}")


def _drawn(index: int, view: str, name: str, item):
    """``item``, or what it draws where it is a function (a view's deferred overlay or annotations)."""
    if not callable(item):
        return item
    item = item()
    if name == "overlay":
        _check_picture(index, view, name, item)
    return item


def _versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for dist in ("silpose", "numpy", "opencv-python-headless", "taichi", "mcap",
                 "mcap-protobuf-support", "foxglove-schemas-protobuf", "protobuf"):
        try:
            out[dist] = _importlib_metadata.version(dist)
        except _importlib_metadata.PackageNotFoundError:
            pass
    return out


class RunLog:
    """Writes a tracking run to an MCAP file, one :class:`FrameRecord` at a time.

    Parameters
    ----------
    path
        Output ``.mcap`` file, emptied and written in place (under an exclusive lock:
        see *What is refused*).
    metadata
        Configuration, camera, model: a JSON-serialisable dict. ``versions`` of
        the installed packages is added unless given.
    images
        Write the image channels (``/camera/image``, ``/silhouette``,
        ``/overlay``); ``False`` leaves them out.
    image_every
        Write images for every k-th frame written only (1: all).
    compression
        ``"zstd"``, ``"lz4"`` or ``"none"``, per chunk.
    flush_every
        Finish the chunk and flush the file after this many frames.
    fsync
        Also ``os.fsync`` at each flush.
    jpeg_quality
        Quality of the JPEG images, 1–100.
    chunk_size
        mcap also finishes a chunk once it holds this many bytes (a cap on
        memory when ``flush_every`` frames of images are large).

    Use it as a context manager; leaving the block (even by an exception)
    writes what is queued and finishes the file.

    Threading
    ---------
    :meth:`RunLog.write_frame` only checks a record (and turns its JSON parts into
    text, so that a bad record raises there and writes nothing) and queues it. One
    writer thread per log draws the views' deferred overlays and annotations
    (:class:`~.schema.ViewRecord`), encodes the images, builds the messages and writes them,
    in order, while the caller goes on; at most :data:`QUEUED_FRAMES` frames wait,
    and a further ``write_frame`` blocks until there is room (a slow disk slows the
    tracker instead of filling memory). The writer reads the record later, so its
    arrays must not be changed after the call. An error on the writer thread (disk
    full, an image that does not encode) stops it: the frames after it are dropped,
    and the next ``write_frame``, ``flush`` or ``close`` raises a ``RuntimeError``
    whose cause is that error: a :class:`LogWriteError` (also a one-line
    ``UserError``) when the file system refused the write.

    What is refused
    ---------------
    The file is opened under an exclusive advisory lock
    (:func:`~silpose.tracking.outputs.lock_output`), taken before it is emptied
    and held until it is closed: a second ``RunLog`` on the same file, in any
    process, is refused with a ``UserError`` and the first one's file is left
    as it is. Whether an existing file may be replaced at all is the caller's
    decision (:func:`~silpose.tracking.outputs.check_outputs`, ``--overwrite``).

    What a crash leaves
    -------------------
    Messages are grouped in zstd chunks, and a chunk reaches the file only when it
    is finished. The writer thread finishes the chunk and flushes the file after
    every ``flush_every`` frames, once it has written them (and mcap starts a new
    chunk on its own once one passes ``chunk_size``); ``frames_flushed`` counts the
    frames flushed so far, ``frames_written`` those handed to ``write_frame``.
    So:

    * leaving the ``with`` block, normally or by an exception (Ctrl-C included),
      writes every queued frame and finishes the file: summary, index and footer,
      every frame handed to ``write_frame`` readable (interpreter exit does the
      same for a log never closed);
    * if the process dies without that (SIGKILL, a segfault), every frame up to the
      last completed flush is in the file and readable with :func:`read_log` /
      :func:`log_summary`, which report the file as truncated; the frames after it
      are lost: those the writer thread took since (at most ``flush_every``) and
      those still queued (at most :data:`QUEUED_FRAMES`);
    * with ``fsync=True`` each flush also reaches the disk, so the same holds after
      a power loss; without it, the flushed data is in the OS page cache only;
    * SIGTERM is Ctrl-C for the ``silpose`` command line, so ``timeout``, ``kill``
      and service managers leave a finished file too;
    * when the disk fills up or a file-size limit is reached, the writer stops at
      the failed write (a :class:`LogWriteError`): the frames of every chunk
      finished before it are readable, as after a SIGKILL;
    * a chunk damaged later (a flipped bit, a bad sector) costs its own frames only:
      the reader skips it and resynchronises on the next one.
    """

    def __init__(self, path: str | os.PathLike, *, metadata: dict, images: bool = True,
                 image_every: int = 1, compression: str = "zstd", flush_every: int = 5,
                 fsync: bool = False, jpeg_quality: int = 90,
                 chunk_size: int = 8 * 1024 * 1024):
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f"compression must be one of {', '.join(kinds)}, got {compression!r}")
        if image_every < 1 or flush_every < 1:
            raise ValueError("image_every and flush_every must be >= 1")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        if not isinstance(metadata, dict):
            raise TypeError("metadata must be a dict")
        self.metadata = {**metadata, "versions": metadata.get("versions", _versions())}
        text = json.dumps(self.metadata)  # fails here, at the door, if not JSON-serialisable
        self.images, self.image_every = images, image_every
        self.flush_every, self.fsync, self.jpeg_quality = flush_every, fsync, jpeg_quality
        self.frames_written = 0  # handed to write_frame (caller's thread)
        self.frames_flushed = 0  # flushed to the file (writer thread)
        self._frames_done = 0  # written by the writer thread
        self.path = os.fspath(path)
        self._file = lock_output(path)
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
            self._writer.start(profile="", library=f"silpose/{self.metadata['versions'].get('silpose', '?')} "
                                                   f"{LIBRARY_IDENTIFIER}")
            self._channels: dict[str, int] = {}
            self._protobuf = protobuf_classes()
            self._writer.add_metadata("silpose", {
                k: v if isinstance(v, str) else json.dumps(v) for k, v in self.metadata.items()})
            self._write("/config", 0, 0, text.encode())
            self._flush()  # a crash from here on leaves a readable file, with its config
        except OSError as exc:
            with contextlib.suppress(OSError):  # closing flushes the buffer, and fails alike
                self._file.close()
            raise self._write_error(exc) from exc
        self._finished = False
        self._error: BaseException | None = None
        self._error_raised = False
        self._queue: queue.Queue = queue.Queue(maxsize=QUEUED_FRAMES)
        # A daemon thread, so that a log never closed cannot hang interpreter exit (the
        # interpreter joins non-daemon threads before it runs atexit handlers, and this one
        # would wait for frames forever); instead atexit closes the log, while daemon
        # threads still run, so the file is finished all the same (atexit holds the log
        # until it is closed).
        self._thread = threading.Thread(target=self._run, name="silpose-runlog", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # -- context manager
    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Write what is queued, finish the file (summary, index, footer) and close it.

        Safe to call twice. Raises the writer thread's error unless already raised.
        """
        if not self._finished:
            self._queue.put(None)  # the writer finishes the file on it and stops
            self._finished = True
        self._thread.join()
        atexit.unregister(self.close)
        if not self._error_raised:
            self._raise_error()

    # -- frames
    def write_frame(self, rec: FrameRecord) -> bool:
        """Check one frame and queue it for the writer thread, which writes its messages,
        ``/fit`` last. Returns whether a flush of the file is due after it (queued too:
        ``frames_flushed`` counts the frames flushed so far).

        Blocks while :data:`QUEUED_FRAMES` frames wait. The record is read later, on the
        writer thread: don't change it or its arrays after the call.
        """
        if self._finished:
            raise ValueError("write_frame on a closed RunLog")
        self._raise_error()
        _check_record(rec)
        truth = None if rec.ground_truth is None else json.dumps(rec.ground_truth).encode()
        fit = json.dumps(rec.fit).encode()  # here, so that a record that is not JSON is refused
        images = self.images and self.frames_written % self.image_every == 0
        flush = (self.frames_written + 1) % self.flush_every == 0
        self._queue.put(partial(self._write_frame, rec, images, truth, fit, flush))
        self.frames_written += 1  # after the put: a frame counts once it is queued
        return flush

    def flush(self) -> None:
        """Wait until the frames queued so far are written, then finish the chunk and hand
        everything to the OS (and the disk if ``fsync``)."""
        if self._finished:
            raise ValueError("flush on a closed RunLog")
        self._queue.put(self._flush)
        self._queue.join()
        self._raise_error()

    def _raise_error(self) -> None:
        """Raise, in the caller's thread, the error that stopped the writer thread."""
        if self._error is not None:
            self._error_raised = True
            if isinstance(self._error, OSError):
                raise self._write_error(self._error) from self._error
            raise RuntimeError(f"writing the run log failed: {self._error!r}") from self._error

    def _write_error(self, exc: OSError) -> LogWriteError:
        return LogWriteError(f"cannot write the run log {self.path}: {exc.strerror or exc}; "
                             f"it holds the first {self.frames_flushed} frames", param="output")

    # -- the writer thread
    def _run(self) -> None:
        """Run the queued jobs in order; ``None`` finishes the file and ends the thread."""
        while (job := self._queue.get()) is not None:
            if self._error is None:  # after an error the rest is dropped (the caller is told)
                self._attempt(job)
            self._queue.task_done()
        self._attempt(self._finish)

    def _attempt(self, job: Callable[[], None]) -> None:
        try:
            job()
        except BaseException as exc:  # kept for the caller's thread, the first one only
            self._error = self._error or exc

    def _write_frame(self, rec: FrameRecord, images: bool, truth: bytes | None, fit: bytes,
                     flush: bool) -> None:
        """Encode and write one frame's messages, ``/fit`` last, then flush if due."""
        t = int(round(rec.time_s * 1e9))
        messages = []  # encoded first, so that a record that fails to encode writes nothing
        for v in rec.views:
            if images:
                for name in IMAGE_KINDS:
                    img = _drawn(rec.index, v.name, name, getattr(v, name))
                    if img is not None:  # the mask losslessly, the pictures as JPEG
                        fmt = "png" if name == "silhouette" else "jpeg"
                        messages.append((view_topic(v.name, name), image_message(
                            t, img, fmt, frame_id=v.name, jpeg_quality=self.jpeg_quality)))
                drawn = _drawn(rec.index, v.name, "annotations", v.annotations)
                if drawn is not None:
                    messages.append((view_topic(v.name, "annotations"), annotations_message(t, drawn)))
            if v.calibration is not None:
                messages.append((view_topic(v.name, "calibration"), calibration_message(t, v.calibration)))
        cameras = [v.calibration for v in rec.views if v.calibration is not None]
        if rec.parts:
            messages.append(("/model/scene", scene_message(t, rec.parts)))
        if rec.joints or cameras:
            messages.append(("/model/transforms", transforms_message(t, rec.joints, cameras)))
        if truth is not None:
            messages.append(("/ground_truth", truth))
        messages.append(("/fit", fit))
        for topic, data in messages:
            self._write(topic, t, rec.index, data)
        self._frames_done += 1
        if flush:
            self._flush()

    def _flush(self) -> None:
        self._writer.flush()
        self._sync()
        self.frames_flushed = self._frames_done

    def _finish(self) -> None:
        try:
            self._writer.finish()
            self._sync()
        finally:
            self._file.close()
        self.frames_flushed = self._frames_done

    def _sync(self) -> None:
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    # -- channels and messages
    def _write(self, topic: str, log_time: int, seq: int, data: bytes) -> None:
        if topic not in self._channels:
            self._channels[topic] = self._register(channel(topic))
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time,
                                 publish_time=log_time, sequence=seq, data=data)

    def _register(self, spec: ChannelSpec) -> int:
        if spec.encoding == "protobuf":
            from mcap_protobuf.schema import register_schema

            schema_id = register_schema(self._writer, self._protobuf[spec.schema])
        else:
            schema_id = self._writer.register_schema(
                name=spec.schema, encoding="jsonschema",
                data=json.dumps(JSON_SCHEMAS[spec.schema]).encode())
        return self._writer.register_channel(topic=spec.topic, message_encoding=spec.encoding,
                                             schema_id=schema_id)
