"""The MCAP run log: one file per tracking run, written frame by frame.

Writing
-------
:class:`RunLog` writes a :class:`FrameRecord` per frame onto these channels
(``CHANNELS`` holds the table), each message stamped with the frame's time in
the video (log time, ns) and its frame index (the MCAP ``sequence`` field):

* ``/config`` (``silpose.Config``, JSON): the run's metadata, once, at time 0;
* ``/camera/image`` (``foxglove.CompressedImage``): the input frame, JPEG;
* ``/silhouette`` (``foxglove.CompressedImage``): the extracted mask, PNG;
* ``/overlay`` (``foxglove.CompressedImage``): the model drawn on the frame, JPEG;
* ``/model/scene`` (``foxglove.SceneUpdate``): one entity, an ellipsoid per body part;
* ``/model/transforms`` (``foxglove.FrameTransforms``): one transform per joint,
  relative to its parent (the root's to ``world``);
* ``/ground_truth`` (``silpose.GroundTruth``, JSON): the true pose (built-in demo);
* ``/fit`` (``silpose.Fit``, JSON, :data:`FIT_SCHEMA`): params, energies, status, timings.

Images use frame_id ``camera``, the scene ``world``.

``/fit`` is the last message of every frame, so a frame counts as present in a
file exactly when its ``/fit`` message is. The same metadata is also written as
an MCAP metadata record named ``silpose`` (string values, nested objects as
JSON) for tools that show metadata (``mcap info``, Foxglove).

Threading
---------
:meth:`RunLog.write_frame` only checks a record (and turns its JSON parts into
text, so that a bad record raises there and writes nothing) and queues it. One
writer thread per log encodes the images, builds the messages and writes them,
in order, while the caller goes on; at most :data:`QUEUED_FRAMES` frames wait,
and a further ``write_frame`` blocks until there is room (a slow disk slows the
tracker instead of filling memory). The writer reads the record later, so its
arrays must not be changed after the call. An error on the writer thread (disk
full, an image that does not encode) stops it: the frames after it are dropped,
and the next ``write_frame``, ``flush`` or ``close`` raises a ``RuntimeError``
whose cause is that error.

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
  a power loss; without it, the flushed data is in the OS page cache only.

Reading
-------
:func:`read_log` yields a :class:`LogFrame` per frame; :func:`log_summary`
gathers counts and statistics. Both read the file sequentially in one pass
(mcap's :class:`~mcap.stream_reader.StreamReader`), which needs no footer: on a
truncated file they stop at the first incomplete chunk and keep what came
before it.
"""

from __future__ import annotations

import atexit
import json
import os
import queue
import struct
import sys
import threading
from dataclasses import dataclass
from functools import partial
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

__all__ = [
    "CHANNELS", "FAILURE_STATUSES", "FIT_SCHEMA", "FrameRecord", "Joint", "LogFrame",
    "LogReader", "Part", "QUEUED_FRAMES", "RunLog", "log_summary", "read_log",
]

# ----------------------------------------------------------------------------- schemas
FIT_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.Fit",
    "description": "The result of fitting the body model to one frame's silhouette.",
    "type": "object",
    "required": ["index", "param_names", "params"],
    "properties": {
        "index": {"type": "integer", "description": "frame index in the source"},
        "time_s": {"type": "number", "description": "frame time in the source, seconds"},
        "param_names": {"type": "array", "items": {"type": "string"}},
        "params": {"type": "array", "items": {"type": "number"},
                   "description": "fitted parameters, in the order of param_names (m, rad)"},
        "energy": {"type": "number", "description": "final total energy"},
        "terms": {"type": "object", "additionalProperties": {"type": "number"},
                  "description": "final value of each energy term, by name"},
        "iterations": {"type": "integer"},
        "lambda": {"type": "number", "description": "final Levenberg-Marquardt damping"},
        "status": {"type": "string",
                   "description": "e.g. xtol, ftol, max_iterations, recovered, failed, no_person"},
        "iou": {"type": ["number", "null"],
                "description": "intersection over union of model and observed silhouettes"},
        "timings_ms": {"type": "object", "additionalProperties": {"type": "number"},
                       "description": "wall time by stage, milliseconds; their sum is the frame's"},
    },
    "additionalProperties": True,
}

GROUND_TRUTH_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.GroundTruth",
    "description": "The true pose of a synthetic frame (built-in demo).",
    "type": "object",
    "properties": {
        "index": {"type": "integer"},
        "param_names": {"type": "array", "items": {"type": "string"}},
        "params": {"type": "array", "items": {"type": "number"}},
    },
    "additionalProperties": True,
}

CONFIG_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.Config",
    "description": "Configuration, camera, model and versions of a run.",
    "type": "object",
    "additionalProperties": True,
}

#: Fit statuses counted as tracking failures in :func:`log_summary`.
FAILURE_STATUSES = frozenset({"failed"})


@dataclass(frozen=True)
class ChannelSpec:
    """A channel of the run log: topic, schema name and encodings."""

    topic: str
    schema: str
    encoding: str  # "protobuf" or "json"


def _protobuf_classes() -> dict:
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    return {c.DESCRIPTOR.full_name: c for c in (CompressedImage, FrameTransforms, SceneUpdate)}


_JSON_SCHEMAS = {s["title"]: s for s in (FIT_SCHEMA, GROUND_TRUTH_SCHEMA, CONFIG_SCHEMA)}

CHANNELS: dict[str, ChannelSpec] = {c.topic: c for c in (
    ChannelSpec("/config", "silpose.Config", "json"),
    ChannelSpec("/camera/image", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/silhouette", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/overlay", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/model/scene", "foxglove.SceneUpdate", "protobuf"),
    ChannelSpec("/model/transforms", "foxglove.FrameTransforms", "protobuf"),
    ChannelSpec("/ground_truth", "silpose.GroundTruth", "json"),
    ChannelSpec("/fit", "silpose.Fit", "json"),
)}
#: The image channels, by the name of the record field they hold.
IMAGE_TOPICS = {"image": "/camera/image", "silhouette": "/silhouette", "overlay": "/overlay"}
#: Frames that may wait for a log's writer thread; ``write_frame`` blocks beyond.
QUEUED_FRAMES = 2


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Part:
    """A body part drawn as an ellipsoid: world pose (4×4), semi-axes (m), RGBA in [0, 1]."""

    name: str
    pose: np.ndarray
    semi_axes: Sequence[float]
    color: Sequence[float] = (0.8, 0.8, 0.8, 1.0)


@dataclass(frozen=True)
class Joint:
    """A joint frame: name, parent joint name (``None`` for the root) and world pose (4×4)."""

    name: str
    parent: str | None
    pose: np.ndarray


@dataclass
class FrameRecord:
    """Everything logged for one frame. Only ``index``, ``time_s`` and ``fit`` are required.

    ``fit`` follows :data:`FIT_SCHEMA` (``index`` must equal the record's) and is
    written as given; images are BGR uint8 ``(H, W, 3)``, the silhouette a bool
    ``(H, W)`` mask.
    """

    index: int
    time_s: float
    fit: dict
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | None = None
    parts: Sequence[Part] = ()
    joints: Sequence[Joint] = ()
    ground_truth: dict | None = None


@dataclass
class LogFrame:
    """One frame read back from a run log; images only when asked for and present."""

    index: int
    time_s: float
    fit: dict
    ground_truth: dict | None = None
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | None = None


# ----------------------------------------------------------------------------- writer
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
    for name in ("image", "overlay"):
        img = getattr(rec, name)
        if img is not None and (img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3):
            raise ValueError(f"frame {rec.index}: {name} must be uint8 (H, W, 3), "
                             f"got {img.dtype} {img.shape}")
    if rec.silhouette is not None and (rec.silhouette.dtype != bool or rec.silhouette.ndim != 2):
        raise ValueError(f"frame {rec.index}: silhouette must be a bool (H, W) mask")
    for p in rec.parts:
        if np.shape(p.pose) != (4, 4) or np.shape(p.semi_axes) != (3,) or len(p.color) != 4:
            raise ValueError(f"frame {rec.index}: part {p.name!r} needs a 4x4 pose, 3 semi-axes, RGBA")
    names = {j.name for j in rec.joints}
    for j in rec.joints:
        if np.shape(j.pose) != (4, 4):
            raise ValueError(f"frame {rec.index}: joint {j.name!r} needs a 4x4 pose")
        if j.parent is not None and j.parent not in names:
            raise ValueError(f"frame {rec.index}: joint {j.name!r} has unknown parent {j.parent!r}")


def _quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` of a 3×3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    return tuple(float(v) for v in q)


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
        Output ``.mcap`` file (overwritten).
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
    writes what is queued and finishes the file. Frames are encoded and written
    on a writer thread; see the module docstring for its errors and for what a
    crash leaves.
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
        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        self._writer.start(profile="", library=f"silpose/{self.metadata['versions'].get('silpose', '?')} "
                                               f"{LIBRARY_IDENTIFIER}")
        self._channels: dict[str, int] = {}
        self._protobuf = _protobuf_classes()
        self._writer.add_metadata("silpose", {
            k: v if isinstance(v, str) else json.dumps(v) for k, v in self.metadata.items()})
        self._write("/config", 0, 0, text.encode())
        self._flush()  # a crash from here on leaves a readable file, with its config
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
            raise RuntimeError(f"writing the run log failed: {self._error!r}") from self._error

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
        if images:
            for name, topic in IMAGE_TOPICS.items():
                img = getattr(rec, name)
                if img is not None:  # the mask losslessly, the pictures as JPEG
                    fmt = "png" if name == "silhouette" else "jpeg"
                    messages.append((topic, self._image(t, img, fmt)))
        if rec.parts:
            messages.append(("/model/scene", self._scene(t, rec.parts)))
        if rec.joints:
            messages.append(("/model/transforms", self._transforms(t, rec.joints)))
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
            self._channels[topic] = self._register(CHANNELS[topic])
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time,
                                 publish_time=log_time, sequence=seq, data=data)

    def _register(self, spec: ChannelSpec) -> int:
        if spec.encoding == "protobuf":
            from mcap_protobuf.schema import register_schema

            schema_id = register_schema(self._writer, self._protobuf[spec.schema])
        else:
            schema_id = self._writer.register_schema(
                name=spec.schema, encoding="jsonschema",
                data=json.dumps(_JSON_SCHEMAS[spec.schema]).encode())
        return self._writer.register_channel(topic=spec.topic, message_encoding=spec.encoding,
                                             schema_id=schema_id)

    def _image(self, t: int, img: np.ndarray, fmt: str) -> bytes:
        import cv2

        if fmt == "png":
            ok, buf = cv2.imencode(".png", img.astype(np.uint8) * 255)
        else:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise ValueError(f"cannot encode a {img.shape} image as {fmt}")
        msg = self._protobuf["foxglove.CompressedImage"](
            frame_id="camera", data=buf.tobytes(), format=fmt)
        msg.timestamp.FromNanoseconds(t)
        return msg.SerializeToString()

    def _scene(self, t: int, parts: Sequence[Part]) -> bytes:
        from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity

        entity = SceneEntity(frame_id="world", id="body")
        entity.timestamp.FromNanoseconds(t)
        for p in parts:
            sphere = entity.spheres.add()
            _set_pose(sphere.pose, p.pose)
            sx, sy, sz = (2.0 * float(a) for a in p.semi_axes)
            sphere.size.x, sphere.size.y, sphere.size.z = sx, sy, sz
            r, g, b, a = (float(c) for c in p.color)
            sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = r, g, b, a
            entity.metadata.add(key=f"part{len(entity.spheres) - 1}", value=p.name)
        return self._protobuf["foxglove.SceneUpdate"](entities=[entity]).SerializeToString()

    def _transforms(self, t: int, joints: Sequence[Joint]) -> bytes:
        world = {j.name: np.asarray(j.pose, dtype=np.float64) for j in joints}
        msg = self._protobuf["foxglove.FrameTransforms"]()
        for j in joints:
            rel = world[j.name] if j.parent is None else np.linalg.solve(world[j.parent], world[j.name])
            tf = msg.transforms.add(parent_frame_id=j.parent or "world", child_frame_id=j.name)
            tf.timestamp.FromNanoseconds(t)
            tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in rel[:3, 3])
            qx, qy, qz, qw = _quaternion(rel[:3, :3])
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
        return msg.SerializeToString()


def _set_pose(pose_msg: Any, matrix: np.ndarray) -> None:
    m = np.asarray(matrix, dtype=np.float64)
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = (float(v) for v in m[:3, 3])
    qx, qy, qz, qw = _quaternion(m[:3, :3])
    pose_msg.orientation.x, pose_msg.orientation.y = qx, qy
    pose_msg.orientation.z, pose_msg.orientation.w = qz, qw


# ----------------------------------------------------------------------------- reader
@dataclass(frozen=True)
class LogMessage:
    """A raw message of a run log, with its channel's topic, schema and encodings."""

    topic: str
    schema: str
    schema_encoding: str
    message_encoding: str
    sequence: int
    log_time: int
    data: bytes


class LogReader:
    """Sequential reader of a run log that tolerates a truncated or damaged tail.

    After a full pass of :meth:`messages`, ``truncated`` tells whether the file
    ended before its footer (or broke), and ``problem`` says how.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no such run log: {self.path}")
        with open(self.path, "rb") as fh:
            if fh.read(8) != b"\x89MCAP0\r\n":
                raise ValueError(f"{self.path} is not an MCAP file")
        self.truncated: bool = False
        self.problem: str | None = None
        self._schemas: dict[str, Any] = {}
        self._decoders: dict[str, Callable[[bytes], Any]] = {}

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[LogMessage]:
        """Every message in file order (= frame order), optionally of these topics only."""
        import zstandard
        from mcap.exceptions import McapError
        from mcap.records import Channel, Footer, Message, Schema
        from mcap.stream_reader import StreamReader

        self.truncated, self.problem = True, "the file ends before its footer"
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        size = self.path.stat().st_size
        with open(self.path, "rb") as fh:
            records = StreamReader(fh, validate_crcs=True).records
            while True:
                try:
                    rec = next(records)
                except StopIteration:
                    break
                except (McapError, ValueError, struct.error, zstandard.ZstdError) as exc:
                    at_end = fh.tell() >= size
                    self.problem = ("the file ends in the middle of a record" if at_end else
                                    f"corrupt data before byte {fh.tell()}: {exc or type(exc).__name__}")
                    break
                if isinstance(rec, Schema):
                    schemas[rec.id] = self._schemas[rec.name] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Footer):
                    self.truncated, self.problem = False, None
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None or (topics is not None and ch.topic not in topics):
                        continue
                    sc = schemas.get(ch.schema_id)
                    yield LogMessage(ch.topic, sc.name if sc else "", sc.encoding if sc else "",
                                     ch.message_encoding, rec.sequence, rec.log_time, rec.data)

    def decode(self, msg: LogMessage) -> Any:
        """The content of a message from :meth:`messages`: a dict for JSON, a protobuf
        message (decoded with the file's own schema) for protobuf."""
        if msg.message_encoding == "json":
            return json.loads(msg.data)
        if msg.message_encoding != "protobuf":
            raise ValueError(f"{msg.topic}: cannot decode message encoding {msg.message_encoding!r}")
        if msg.schema not in self._decoders:
            from mcap_protobuf.decoder import DecoderFactory

            self._decoders[msg.schema] = DecoderFactory().decoder_for(
                "protobuf", self._schemas[msg.schema])
        return self._decoders[msg.schema](msg.data)


def _decode_image(data: bytes, mask: bool = False) -> np.ndarray:
    import cv2

    flag = cv2.IMREAD_GRAYSCALE if mask else cv2.IMREAD_COLOR
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise ValueError("an image in the log does not decode")
    return img > 127 if mask else img


def read_log(path: str | os.PathLike, *, images: bool | Iterable[str] = False) -> Iterator[LogFrame]:
    """Yield the frames of a run log in order, as :class:`LogFrame` records.

    Parameters
    ----------
    path
        A ``.mcap`` file written by :class:`RunLog`, complete or truncated.
    images
        Also decode ``/camera/image``, ``/silhouette`` (bool mask) and
        ``/overlay`` where the frame has them (``True``), or only those named
        (e.g. ``["overlay"]``), into the fields of the same names.

    Notes
    -----
    A frame is yielded when its ``/fit`` message (the last of each frame) is
    read, so a truncated file yields every frame it holds completely. The path
    and ``images`` are checked on the call, before the first frame is asked for.
    """
    reader = LogReader(path)
    wanted = set(IMAGE_TOPICS) if images is True else set(images or ())
    if wanted - set(IMAGE_TOPICS):
        raise ValueError(f"unknown images {sorted(wanted - set(IMAGE_TOPICS))}; "
                         f"choose from {', '.join(IMAGE_TOPICS)}")
    return _frames(reader, {IMAGE_TOPICS[name]: name for name in wanted})


def _frames(reader: LogReader, fields: dict[str, str]) -> Iterator[LogFrame]:
    """Assemble frames from the messages; ``fields`` maps image topics to field names."""
    topics = ["/fit", "/ground_truth", *fields]
    pending: dict[str, Any] = {}
    seq = None
    for msg in reader.messages(topics):
        if msg.sequence != seq:
            pending, seq = {}, msg.sequence
        if msg.topic == "/fit":
            yield LogFrame(index=msg.sequence, time_s=msg.log_time / 1e9,
                           fit=reader.decode(msg), **pending)
        elif msg.topic == "/ground_truth":
            pending["ground_truth"] = reader.decode(msg)
        else:
            img = reader.decode(msg)
            pending[fields[msg.topic]] = _decode_image(img.data, msg.topic == "/silhouette")


def _mean(values: list) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def log_summary(path: str | os.PathLike) -> dict:
    """Counts and statistics of a run log, complete or truncated.

    Returns a dict with ``path``, ``frames`` (complete frames in the file),
    ``first_index``/``last_index``, ``time_span_s`` ``[first, last]``,
    ``truncated`` and ``problem``, ``channels`` (``topic``, ``schema``,
    ``schema_encoding``, ``message_encoding``, ``messages``), ``config`` (the
    ``/config`` message) and ``stats``: ``mean_iou``, ``mean_energy``,
    ``mean_iterations``, ``failures`` (status in :data:`FAILURE_STATUSES`),
    ``status_counts``, ``mean_ms`` per frame (sum of ``timings_ms``),
    ``processing_fps`` (1000 / ``mean_ms``) and ``mean_timings_ms`` by stage.
    """
    reader = LogReader(path)
    channels: dict[str, dict] = {}
    fits: list[dict] = []
    times: list[float] = []
    config = None
    for msg in reader.messages():
        ch = channels.setdefault(msg.topic, {
            "topic": msg.topic, "schema": msg.schema, "schema_encoding": msg.schema_encoding,
            "message_encoding": msg.message_encoding, "messages": 0})
        ch["messages"] += 1
        if msg.topic == "/fit":
            fits.append(reader.decode(msg))
            times.append(msg.log_time / 1e9)
        elif msg.topic == "/config":
            config = reader.decode(msg)
    stages: dict[str, list] = {}
    for f in fits:
        for k, v in (f.get("timings_ms") or {}).items():
            stages.setdefault(k, []).append(v)
    frame_ms = _mean([sum((f.get("timings_ms") or {}).values()) for f in fits if f.get("timings_ms")])
    statuses = [str(f.get("status")) for f in fits if f.get("status") is not None]
    return {
        "path": str(reader.path),
        "frames": len(fits),
        "first_index": fits[0]["index"] if fits else None,
        "last_index": fits[-1]["index"] if fits else None,
        "time_span_s": [times[0], times[-1]] if times else None,
        "truncated": reader.truncated,
        "problem": reader.problem,
        "channels": sorted(channels.values(), key=lambda c: c["topic"]),
        "config": config,
        "stats": {
            "mean_iou": _mean([f.get("iou") for f in fits]),
            "mean_energy": _mean([f.get("energy") for f in fits]),
            "mean_iterations": _mean([f.get("iterations") for f in fits]),
            "failures": sum(s in FAILURE_STATUSES for s in statuses),
            "status_counts": {s: statuses.count(s) for s in sorted(set(statuses))},
            "mean_ms": frame_ms,
            "processing_fps": 1000.0 / frame_ms if frame_ms else None,
            "mean_timings_ms": {k: _mean(v) for k, v in stages.items()},
        },
    }
