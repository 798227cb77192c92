"""The run log's reader: frames back from a complete, truncated or damaged MCAP file.

:func:`read_log` yields a :class:`~.schema.LogFrame` per frame. It reads the file
sequentially in one pass (mcap's :class:`~mcap.stream_reader.StreamReader`),
which needs no footer: on a truncated file it stops at the first incomplete
chunk and keeps what came before it.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from .schema import IMAGE_TOPICS, LogFrame

__all__ = ["LogMessage", "LogReader", "read_log"]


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
