"""The top-level records of an MCAP file that may be truncated or damaged, with resynchronisation.

An MCAP file is the magic, then records: an opcode byte, a little-endian
``uint64`` length and that many bytes (the MCAP specification). :func:`scan`
walks them in file order. A record that cannot be read (an unknown opcode, a
length past the end of the file, a chunk whose sizes disagree, a chunk that
does not decompress or fails its CRC) becomes a :class:`Damage` and the scan
resynchronises on the next *chunk* (or the data section's end) that is whole:
the bytes ``06`` + a length < 2**40 where a chunk's own sizes agree and, when
its chunks are opened, whose CRC holds. So a bad chunk costs its own messages
only, and a chunk is never read in part.

Examples
--------
>>> damage = list(scan(b"\\x89MCAP0\\r\\n\\xff", open_chunks=False))
>>> damage[0].reason
'the file ends in the middle of a record'
"""

from __future__ import annotations

import hashlib
import io
import re
import struct
from dataclasses import dataclass
from typing import Iterator

__all__ = ["CHUNK", "FOOTER", "MAGIC", "Damage", "Record", "scan", "summary"]

MAGIC = b"\x89MCAP0\r\n"
FOOTER, CHUNK = 0x02, 0x06
_HEAD = struct.Struct("<BQ")              # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")     # start time, end time, uncompressed size, crc, compression length
_COMPRESSIONS = ("", "zstd", "lz4")
_MAX_UNCOMPRESSED = 1 << 33               # a chunk claiming more is damaged, not allocated
# where a resynchronisation may land: a chunk with a length < 2**40, or the data section's end
_LANDING = re.compile(rb"\x06.{5}\x00\x00\x00|\x0f\x04\x00{7}", re.S)


@dataclass(frozen=True)
class Damage:
    """Bytes ``start:end`` of the file skipped, and why."""

    start: int
    end: int
    reason: str


@dataclass(frozen=True)
class Record:
    """A whole top-level record at ``start:end``: its opcode and what it holds (the records
    inside a chunk that was opened, else the record itself; nothing for a chunk not opened)."""

    start: int
    end: int
    opcode: int
    records: list


class _Bad(Exception):
    pass


def _readers() -> dict:
    from mcap import records as r
    from mcap.opcode import Opcode as O

    return {O.HEADER: r.Header.read, O.FOOTER: r.Footer.read, O.SCHEMA: r.Schema.read,
            O.CHANNEL: r.Channel.read, O.MESSAGE_INDEX: r.MessageIndex.read,
            O.CHUNK_INDEX: r.ChunkIndex.read, O.ATTACHMENT: r.Attachment.read,
            O.ATTACHMENT_INDEX: r.AttachmentIndex.read, O.STATISTICS: r.Statistics.read,
            O.METADATA: r.Metadata.read, O.METADATA_INDEX: r.MetadataIndex.read,
            O.SUMMARY_OFFSET: r.SummaryOffset.read, O.DATA_END: r.DataEnd.read}


_READERS: dict = {}


def _parse(opcode: int, content: bytes):
    """One non-chunk record from its content; raises _Bad when the bytes do not hold it."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Message

    if not _READERS:
        _READERS.update(_readers())
    stream = ReadDataStream(io.BytesIO(content))
    try:  # damaged bytes fail in the decoders' own ways (EndOfFile, UnicodeDecodeError, struct.error)
        rec = Message.read(stream, len(content)) if opcode == Opcode.MESSAGE else _READERS[opcode](stream)
    except Exception as exc:
        raise _Bad(f"a record that does not parse ({type(exc).__name__})") from None
    if stream.count != len(content):  # writers pad nothing: padding is a length gone wrong
        raise _Bad("a record whose length disagrees with its content")
    return rec


def _open_chunk(buf, start: int, end: int) -> list:
    """The records inside the chunk at ``start:end``, its sizes and CRC checked."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    t0, t1, size, crc, n = _CHUNK_HEAD.unpack_from(buf, start + 9)
    if n > 8:
        raise _Bad("a chunk with an unknown compression")
    compression = bytes(buf[start + 41:start + 41 + n])
    (length,) = struct.unpack_from("<Q", buf, start + 41 + n)
    data = start + 49 + n
    if data + length != end:
        raise _Bad("a chunk whose sizes disagree")
    if compression.decode("latin-1") not in _COMPRESSIONS or size > _MAX_UNCOMPRESSED:
        raise _Bad("a chunk with an unknown compression")
    chunk = Chunk(compression=compression.decode(), data=bytes(buf[data:end]), message_end_time=t1,
                  message_start_time=t0, uncompressed_crc=crc, uncompressed_size=size)
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as exc:  # CRCValidationError, ZstdError, lz4's RuntimeError, EndOfFile
        kind = "fails its CRC" if type(exc).__name__ == "CRCValidationError" else "does not decompress"
        raise _Bad(f"a chunk that {kind}") from None


def _record(buf, pos: int, limit: int, open_chunks: bool) -> Record:
    if pos + 9 > limit:
        raise _Bad("the file ends in the middle of a record")
    opcode, length = _HEAD.unpack_from(buf, pos)
    end = pos + 9 + length
    if not 0x01 <= opcode <= 0x0F:
        raise _Bad(f"an unknown record type 0x{opcode:02x}")
    if end > limit:
        raise _Bad("the file ends in the middle of a record")
    if opcode == CHUNK:
        if length < 40:
            raise _Bad("a chunk too short for its header")
        if open_chunks:
            return Record(pos, end, opcode, _open_chunk(buf, pos, end))
        _, _, size, _, n = _CHUNK_HEAD.unpack_from(buf, pos + 9)
        ok = n <= 8 and pos + 49 + n <= end and size <= _MAX_UNCOMPRESSED
        if not ok or pos + 49 + n + struct.unpack_from("<Q", buf, pos + 41 + n)[0] != end:
            raise _Bad("a chunk whose sizes disagree")
        return Record(pos, end, opcode, [])
    if opcode == FOOTER and bytes(buf[end:]) != MAGIC:
        raise _Bad("a footer before the end of the file")
    return Record(pos, end, opcode, [_parse(opcode, bytes(buf[pos + 9:end]))])


def _identity(buf, rec: Record) -> bytes:
    """What tells a chunk from any other: its times, sizes and CRC, or without a CRC its bytes."""
    head = bytes(buf[rec.start:rec.start + 41])
    has_crc = _CHUNK_HEAD.unpack_from(head, 9)[3] != 0
    return head if has_crc else hashlib.blake2b(buf[rec.start:rec.end], digest_size=16).digest()


def _landing(buf, pos: int, limit: int, open_chunks: bool) -> int | None:
    """The first offset from ``pos`` where a whole chunk, or the data section's end, starts."""
    while (m := _LANDING.search(buf, pos, limit)) is not None:
        try:
            _record(buf, m.start(), limit, open_chunks)
            return m.start()
        except _Bad:
            pos = m.start() + 1
    return None


def scan(buf, *, open_chunks: bool = True) -> Iterator[Record | Damage]:
    """The records of the MCAP file in ``buf`` (bytes or an mmap) after its magic, in order.

    Parameters
    ----------
    buf
        The whole file.
    open_chunks
        Decompress each chunk, check its CRC and give its records; else only check
        its sizes (a fast first pass).

    Yields
    ------
    Record or Damage
        A :class:`Damage` for every stretch skipped, among them an exact copy of an
        earlier chunk ("a copy of an earlier chunk") and an incomplete record at the
        end of the file ("the file ends in the middle of a record").
    """
    pos, limit, seen = len(MAGIC), len(buf), set()
    while pos < limit:
        try:
            rec = _record(buf, pos, limit, open_chunks)
        except _Bad as exc:
            landing = _landing(buf, pos + 1, limit, open_chunks)
            yield Damage(pos, limit if landing is None else landing, str(exc))
            if landing is None:
                return
            pos = landing
            continue
        if rec.opcode == CHUNK:
            digest = _identity(buf, rec)
            if digest in seen:
                yield Damage(rec.start, rec.end, "a copy of an earlier chunk")
                pos = rec.end
                continue
            seen.add(digest)
        yield rec
        if rec.opcode == FOOTER:
            return  # then only the closing magic
        pos = rec.end


def summary(buf) -> list[Record]:
    """The records of the summary section where the file's footer says it starts, up to the
    first that does not read (none without a whole footer).

    :func:`scan` reaches the summary section only by walking the data section: damage after
    the last whole chunk (in its message indexes or the data section's end) leaves nothing to
    resynchronise on, and the channel definitions copied there would be lost with it.

    Examples
    --------
    >>> summary(MAGIC + b"\\x0f" + bytes(12) + MAGIC)    # a data end but no footer
    []
    """
    foot = len(buf) - len(MAGIC) - 29                 # opcode, length 20, summary start, offsets, CRC
    if foot < len(MAGIC) or bytes(buf[len(buf) - len(MAGIC):]) != MAGIC:
        return []
    opcode, length = _HEAD.unpack_from(buf, foot)
    (start,) = struct.unpack_from("<Q", buf, foot + 9)
    if opcode != FOOTER or length != 20 or not len(MAGIC) <= start < foot:
        return []
    out, pos = [], start
    while pos < foot:
        try:
            rec = _record(buf, pos, foot, open_chunks=False)
        except _Bad:
            break
        out.append(rec)
        pos = rec.end
    return out
