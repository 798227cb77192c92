"""The run log's reader: frames back from a complete, truncated or damaged MCAP file.

:func:`read_log` yields a :class:`~.schema.LogFrame` per frame. It walks the
file's records itself (:func:`~.scan.scan`), which needs no footer and skips
what it cannot read: a truncated file gives every frame before the cut, a chunk
that fails its CRC or its length costs its own frames only (the scan
resynchronises on the next whole chunk), an exact copy of a chunk is skipped and
so is any message of a frame already read whole (files order frames, and a
frame's ``/fit`` is its last message).
The frames lost are named by their indices (:attr:`LogReader.missing`): frames
are logged in order, one ``/fit`` each, so a gap in the indices is a loss.
Channel definitions come from the chunks (CRC-checked) and, for a chunk whose
own definitions were lost, from the copies in the file's summary section.

Every JSON message is checked against its channel's schema
(:data:`~.schema.JSON_SCHEMAS`), so a foreign MCAP whose ``/fit`` has another
shape is a :class:`LogError` naming what does not fit, never a ``KeyError``
later. After a full pass over a truncated or damaged file the reader warns
(:class:`LogWarning`), once, saying what it found.
"""

from __future__ import annotations

import json
import mmap
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from silpose.errors import UserError

from .schema import CAMERA_FRAME, IMAGE_KINDS, JSON_SCHEMAS, LogFrame, channel

__all__ = ["LogError", "LogMessage", "LogReader", "LogWarning", "read_log"]


class LogError(UserError, ValueError):
    """A file that is not an MCAP run log, or holds a message that is not what a run log holds."""


class LogWarning(UserWarning):
    """A run log read in part: truncated, or with damaged stretches skipped."""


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


def _validators() -> dict:
    from jsonschema import Draft202012Validator

    return {name: Draft202012Validator(schema) for name, schema in JSON_SCHEMAS.items()}


_VALIDATORS: dict = {}


class LogReader:
    """Reader of a run log that tolerates truncation and damage.

    After a full pass of :meth:`messages`: ``truncated`` (no intact footer),
    ``damage`` (the :class:`~.scan.Damage` stretches skipped), ``missing`` (the
    ``(first, last)`` frame indices absent), ``frames_seen`` and ``problem``
    (what went wrong, in words, or ``None``).
    """

    def __init__(self, path: str | os.PathLike):
        from .scan import MAGIC

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no such run log: {self.path}")
        with open(self.path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise LogError(f"{self.path} is not an MCAP file")
        self.truncated: bool = False
        self.damage: list = []
        self.missing: list[tuple[int, int]] = []
        self.frames_seen = 0
        self._size = 0
        self._schemas: dict[str, Any] = {}
        self._decoders: dict[str, Callable[[bytes], Any]] = {}

    @property
    def problem(self) -> str | None:
        """What the last pass found wrong, in words (``None``: a complete, intact log)."""
        parts = [f"{d.reason} at bytes {d.start}-{d.end}" for d in self.damage[:3]]
        if len(self.damage) > 3:
            parts.append(f"{len(self.damage) - 3} more damaged stretches")
        if self.missing:
            n = sum(b - a + 1 for a, b in self.missing)
            parts.append(f"{n} frames missing ({', '.join(_span(a, b) for a, b in self.missing[:5])})")
        if self.truncated and not (self.damage and self.damage[-1].end == self._size):
            parts.append("the file ends before its footer")
        return "; ".join(parts) or None

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[LogMessage]:
        """Every message in file order (= frame order), optionally of these topics only."""
        from mcap.records import Channel, Footer, Message, Schema

        from .scan import CHUNK, MAGIC, Damage, scan

        self.truncated, self.damage, self.missing, self.frames_seen = True, [], [], 0
        with open(self.path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            self._size = len(buf)
            spare = _definitions(buf)  # the summary's copies, for chunks whose own were lost
            chunked = spare.pop("chunked")
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            expected, config, seen = None, False, set()  # the first frame's index, from /config
            for item in scan(buf):
                if isinstance(item, Damage):
                    self.damage.append(item)
                    continue
                inside = item.opcode == CHUNK
                for rec in item.records:
                    if isinstance(rec, Schema) and inside:
                        schemas.setdefault(rec.id, rec)
                    elif isinstance(rec, Channel) and inside:
                        channels.setdefault(rec.id, rec)
                    elif isinstance(rec, Footer):
                        self.truncated = bytes(buf[item.end:]) != MAGIC
                    elif isinstance(rec, Message):
                        if chunked and not inside:  # a damaged record that reads as a message
                            self.damage.append(Damage(item.start, item.end, "a message outside any chunk"))
                            continue
                        ch = channels.get(rec.channel_id) or spare["channels"].get(rec.channel_id)
                        if ch is None:
                            continue
                        if ch.topic == "/config":
                            if config:
                                continue
                            config, expected = True, _first_index(rec.data)
                        elif rec.sequence in seen:
                            continue  # of a frame read whole (/fit is its last message): a copy
                        if ch.topic == "/fit":
                            seen.add(rec.sequence)
                        if topics is not None and ch.topic not in topics:
                            continue
                        sc = schemas.get(ch.schema_id) or spare["schemas"].get(ch.schema_id)
                        if sc is not None:
                            self._schemas.setdefault(sc.name, sc)
                        yield LogMessage(ch.topic, sc.name if sc else "", sc.encoding if sc else "",
                                         ch.message_encoding, rec.sequence, rec.log_time, rec.data)
        self.frames_seen, self.missing = len(seen), _gaps(sorted(seen), expected)
        if self.problem:
            warnings.warn(LogWarning(f"{self.path} is {'truncated' if self.truncated else 'damaged'}: "
                                     f"{self.problem}; read {self.frames_seen} frames"))

    def decode(self, msg: LogMessage) -> Any:
        """The content of a message from :meth:`messages`: a dict for JSON (checked against
        its channel's schema), a protobuf message (decoded with the file's own schema).

        Raises
        ------
        LogError
            A message that is not what its channel holds in a run log, named.
        """
        try:
            spec = channel(msg.topic)
        except KeyError:  # not one of ours: decoded as it says, unchecked
            spec = None
        where = f"{self.path}: {msg.topic} message of frame {msg.sequence}"
        if spec is not None and spec.encoding != msg.message_encoding:
            raise LogError(f"{where} is {msg.message_encoding or 'unencoded'}, not {spec.encoding}: "
                           f"not a silpose run log?")
        if msg.message_encoding == "json":
            try:
                value = json.loads(msg.data)
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise LogError(f"{where} is not JSON ({exc})") from None
            if spec is not None:
                _check_json(value, spec.schema, msg, where)
            return value
        if msg.message_encoding != "protobuf":
            raise LogError(f"{msg.topic}: cannot decode message encoding {msg.message_encoding!r}")
        if msg.schema not in self._decoders:
            from mcap_protobuf.decoder import DecoderFactory

            if msg.schema not in self._schemas:
                raise LogError(f"{where} has no protobuf schema in the file")
            self._decoders[msg.schema] = DecoderFactory().decoder_for("protobuf", self._schemas[msg.schema])
        try:
            return self._decoders[msg.schema](msg.data)
        except Exception as exc:  # protobuf's DecodeError, or a schema that is not one
            raise LogError(f"{where} does not decode as {msg.schema} ({type(exc).__name__})") from None


def _span(a: int, b: int) -> str:
    return str(a) if a == b else f"{a}-{b}"


def _gaps(indices: list[int], first: int | None) -> list[tuple[int, int]]:
    """The ``(first, last)`` runs absent from sorted ``indices``, from ``first`` if known."""
    if not indices:
        return []
    runs, after = [], indices[0] if first is None or first > indices[0] else first
    for i in indices:
        if i > after:
            runs.append((after, i - 1))
        after = i + 1
    return runs


def _first_index(config: bytes) -> int | None:
    """The first frame's index as a run's ``/config`` records it (``run.start``), if it does."""
    try:
        start = json.loads(config).get("run", {}).get("start")
    except (ValueError, AttributeError):
        return None
    return start if isinstance(start, int) and start >= 0 else None


def _definitions(buf) -> dict:
    """The schemas and channels outside any chunk (the summary section's copies, also read
    where the footer points, should the walk not reach them), and whether the file has chunks
    at all; one fast pass that opens no chunk."""
    from mcap.records import Channel, Schema

    from .scan import CHUNK, Record, scan, summary

    out: dict = {"schemas": {}, "channels": {}, "chunked": False}
    for item in [*scan(buf, open_chunks=False), *summary(buf)]:
        if isinstance(item, Record):
            out["chunked"] |= item.opcode == CHUNK
            for rec in item.records:
                if isinstance(rec, (Schema, Channel)):
                    out["schemas" if isinstance(rec, Schema) else "channels"].setdefault(rec.id, rec)
    return out


def _check_json(value, schema: str, msg: LogMessage, where: str) -> None:
    """Refuse a JSON message that does not fit its channel's schema (and, for ``/fit``,
    an ``index`` that is not the message's sequence, or names and values of other lengths)."""
    if schema not in JSON_SCHEMAS:
        return
    if not _VALIDATORS:
        _VALIDATORS.update(_validators())
    if isinstance(value, dict):  # run logs write null for a value they lack (a frame without a fit)
        required = JSON_SCHEMAS[schema].get("required", ())
        value = {k: v for k, v in value.items() if v is not None or k in required}
    error = next(iter(_VALIDATORS[schema].iter_errors(value)), None)
    if error is not None:
        at = "/".join(map(str, error.absolute_path))
        raise LogError(f"{where} does not fit {schema}: {f'{at}: ' if at else ''}{error.message}"[:300])
    if msg.topic == "/fit":
        if value["index"] != msg.sequence:
            raise LogError(f"{where} does not fit {schema}: index is {value['index']}")
        if len(value["param_names"]) != len(value["params"]):
            raise LogError(f"{where} does not fit {schema}: {len(value['param_names'])} param_names "
                           f"for {len(value['params'])} params")


def _decode_image(data: bytes, mask: bool = False) -> np.ndarray:
    import cv2
    import numpy as np

    flag = cv2.IMREAD_GRAYSCALE if mask else cv2.IMREAD_COLOR
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise LogError("an image in the log does not decode")
    return img > 127 if mask else img


def read_log(path: str | os.PathLike, *, images: bool | Iterable[str] = False,
             view: str | None = None) -> Iterator[LogFrame]:
    """Yield the frames of a run log in order, as :class:`LogFrame` records.

    Parameters
    ----------
    path
        A ``.mcap`` file written by :class:`RunLog`, complete, truncated or damaged.
    images
        Also decode the view's ``image``, ``silhouette`` (bool mask) and
        ``overlay`` where the frame has them (``True``), or only those named
        (e.g. ``["overlay"]``), into the fields of the same names.
    view
        The view whose images are decoded (``/<view>/image``, ...); default the
        run's first (``camera`` in a single-view run).

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from silpose.tracking.log import FrameRecord, RunLog, ViewRecord
    >>> path = os.path.join(tempfile.mkdtemp(), "run.mcap")
    >>> fit = {"index": 0, "param_names": ["a"], "params": [0.5], "status": "xtol"}
    >>> with RunLog(path, metadata={}) as log:
    ...     _ = log.write_frame(FrameRecord(0, 0.0, fit, views=[ViewRecord(silhouette=np.eye(4, dtype=bool))]))
    >>> [(f.index, f.fit["status"], int(f.silhouette.sum())) for f in read_log(path, images=["silhouette"])]
    [(0, 'xtol', 4)]

    Notes
    -----
    A frame is yielded when its ``/fit`` message (the last of each frame) is
    read, so a truncated file yields every frame it holds completely; a frame
    whose ``/fit`` survived a lost chunk comes with what else of it survived.
    The path and ``images`` are checked on the call, before the first frame is
    asked for. A truncated or damaged file warns (:class:`LogWarning`) at the end.

    Raises
    ------
    LogError
        Not an MCAP file, or a message that does not fit its channel's schema.
    """
    reader = LogReader(path)
    wanted = set(IMAGE_KINDS) if images is True else set(images or ())
    if wanted - set(IMAGE_KINDS):
        raise ValueError(f"unknown images {sorted(wanted - set(IMAGE_KINDS))}; "
                         f"choose from {', '.join(IMAGE_KINDS)}")
    if view is not None and (not view or "/" in view):
        raise ValueError(f"view must be a view's name, got {view!r}")
    return _frames(reader, wanted, view)


def _frames(reader: LogReader, kinds: set, view: str | None) -> Iterator[LogFrame]:
    """Assemble frames from the messages, with the ``kinds`` of images of ``view`` (None:
    the first of the run's ``/config``, which opens the file, else ``camera``)."""
    fields = None if view is None else {f"/{view}/{k}": k for k in kinds}
    pending: dict[str, Any] = {}
    seq = None
    for msg in reader.messages(None if kinds else ["/fit", "/ground_truth"]):
        if fields is None:
            views = (reader.decode(msg).get("views") or [{}]) if msg.topic == "/config" else [{}]
            first = views[0].get("name") if isinstance(views[0], dict) else None
            fields = {f"/{first or CAMERA_FRAME}/{k}": k for k in kinds}
        if msg.sequence != seq:
            pending, seq = {}, msg.sequence
        if msg.topic == "/fit":
            yield LogFrame(index=msg.sequence, time_s=msg.log_time / 1e9,
                           fit=reader.decode(msg), **pending)
        elif msg.topic == "/ground_truth":
            pending["ground_truth"] = reader.decode(msg)
        elif msg.topic in fields:
            img = reader.decode(msg)
            pending[fields[msg.topic]] = _decode_image(img.data, fields[msg.topic] == "silhouette")
