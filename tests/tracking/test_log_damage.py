"""Issue 19, a bad chunk hides nothing: damaged, truncated and foreign logs against mcap's own reading.

The reference for what a log holds is mcap's reader on the intact file (its chunk index and
its stream reader, chunk by chunk); the damage is done at random by hypothesis (truncation at
any byte, flipped bytes, duplicated and dropped chunks). The reader must raise nothing but its
own error, never report a frame that was not written (nor a written one twice, nor altered),
and recover every frame of every chunk left intact.
"""

from __future__ import annotations

import functools
import io
import json
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from silpose.tracking.cli import main
from silpose.tracking.log import (FrameRecord, LogError, LogReader, LogWarning, RunLog, ViewRecord, log_summary,
                                  read_log)

FRAMES = 15
FLUSH = 5  # frames per chunk; the /config chunk comes first


def record(i: int) -> FrameRecord:
    image = np.full((12, 16, 3), 10 * i, np.uint8)
    fit = {"index": i, "time_s": i / 25, "param_names": ["a", "b"], "params": [0.5 * i, -1.0 * i],
           "energy": 1.0 + i, "iterations": i, "status": "xtol", "iou": 0.9, "timings_ms": {"fit": 2.0}}
    return FrameRecord(i, i / 25, fit, [ViewRecord(image=image, silhouette=image[:, :, 0] > 50, overlay=image)],
                       ground_truth={"index": i, "param_names": ["a", "b"], "params": [0.0, 0.0]})


def write_log(path: Path, frames: int = FRAMES) -> None:
    with RunLog(path, metadata={"run": {"start": 0}}, flush_every=FLUSH) as log:
        for i in range(frames):
            log.write_frame(record(i))


@dataclass(frozen=True)
class Chunk:
    start: int
    end: int
    fits: tuple  # the /fit message sequences (frame indices) it holds


@functools.lru_cache(maxsize=1)
def good() -> tuple[bytes, tuple[Chunk, ...], int]:
    """The intact log, its chunks as mcap's index and stream reader see them, and where its
    summary section starts."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "good.mcap"
        write_log(path)
        data = path.read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    fit_channel = next(c.id for c in summary.channels.values() if c.topic == "/fit")
    chunks = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        fits = []
        try:
            for rec in StreamReader(io.BytesIO(data[start:end]), skip_magic=True).records:
                if isinstance(rec, Message) and rec.channel_id == fit_channel:
                    fits.append(rec.sequence)
        except EndOfFile:  # one chunk, no footer after it
            pass
        chunks.append(Chunk(start, end, tuple(fits)))
    summary_start = int.from_bytes(data[-8 - 20:-8 - 12], "little")  # the footer's summary_start
    return data, tuple(chunks), summary_start


def read(data: bytes) -> tuple[list, LogReader] | None:
    """Frames (index, fit) read back from ``data``, and the reader; None when refused with LogError."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "damaged.mcap"
        path.write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogWarning)
            try:
                reader = LogReader(path)
                frames = [(msg.sequence, reader.decode(msg)) for msg in reader.messages(["/fit"])]
                assert [f.index for f in read_log(path)] == [i for i, _ in frames]
            except LogError:
                return None
    return frames, reader


def check(data: bytes, intact: set[int]) -> LogReader | None:
    """Nothing but LogError; only written frames, once each, unaltered; every frame in ``intact``."""
    got = read(data)
    if got is None:
        assert not intact, "refused a file with intact chunks"
        return None
    frames, reader = got
    indices = [i for i, _ in frames]
    assert len(set(indices)) == len(indices), indices
    assert set(indices) <= set(range(FRAMES))
    for i, fit in frames:
        assert fit == record(i).fit
    assert intact <= set(indices), sorted(intact - set(indices))
    return reader


def defining(chunks) -> Chunk:
    """The chunk holding the /fit channel's definition (that of its first message)."""
    return next(c for c in chunks if c.fits)


def test_the_reference_sees_every_frame_in_its_chunk():
    data, chunks, _ = good()
    assert [f for c in chunks for f in c.fits] == list(range(FRAMES))
    assert len(chunks) == 1 + FRAMES // FLUSH


# ----------------------------------------------------------------------------- properties
@settings(max_examples=20, deadline=None)
@given(cut=st.integers(0, 200_000))
def test_truncation_at_any_byte(cut):
    data, chunks, _ = good()
    cut = cut % (len(data) + 1)
    reader = check(data[:cut], {f for c in chunks if c.end <= cut for f in c.fits})
    if reader is not None and cut < len(data):
        assert reader.truncated and reader.problem
    if cut < 8:
        assert reader is None  # not even the magic: not an MCAP file


@settings(max_examples=25, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(1, 255)), min_size=1, max_size=6))
def test_flipped_bytes(flips):
    data, chunks, summary_start = good()
    damaged = bytearray(data)
    at = sorted({pos % len(data) for pos, _ in flips})
    for (pos, mask), p in zip(flips, at):
        damaged[p] ^= mask
    hit = {c for c in chunks if any(c.start <= p < c.end for p in at)}
    # the /fit channel's definition survives in its chunk, or in the summary section's copy
    defined = defining(chunks) not in hit or not any(p >= summary_start for p in at)
    intact = {f for c in chunks if c not in hit for f in c.fits} if defined and min(at) >= 8 else set()
    reader = check(bytes(damaged), intact)
    if min(at) < 8:
        assert reader is None
    elif reader is not None and reader.frames_seen < FRAMES:  # a loss is never silent
        assert reader.problem, "frames lost without a word"


@settings(max_examples=20, deadline=None)
@given(k=st.integers(0, 10), where=st.integers(0, 10))
def test_a_duplicated_chunk_is_read_once(k, where):
    data, chunks, _ = good()
    c = chunks[k % len(chunks)]
    at = chunks[where % len(chunks)].end  # a copy after any chunk, before or after the original
    damaged = data[:at] + data[c.start:c.end] + data[at:]
    reader = check(damaged, set(range(FRAMES)))
    assert reader.missing == [] and any(d.reason == "a copy of an earlier chunk" for d in reader.damage)


@settings(max_examples=20, deadline=None)
@given(k=st.integers(0, 10))
def test_a_dropped_chunk_costs_its_own_frames_and_says_which(k):
    data, chunks, _ = good()
    c = chunks[k % len(chunks)]
    reader = check(data[:c.start] + data[c.end:], {f for d in chunks if d != c for f in d.fits})
    later = [f for d in chunks if d.start > c.start for f in d.fits]
    if c.fits and later:  # a gap before a later frame is named; a lost tail cannot be
        assert reader.missing == [(c.fits[0], c.fits[-1])]
    elif not c.fits:
        assert reader.missing == []


def test_damage_after_the_last_chunk_leaves_the_summary_copies_of_the_channels():
    """Hypothesis found it: a flipped byte in the data section's end (after the last chunk, where
    no chunk follows to resynchronise on) and one in the chunk defining /fit lost every frame, as
    the summary section's copy of the definition was only reached by walking."""
    data, chunks, summary_start = good()
    damaged = bytearray(data)
    damaged[summary_start - 13] ^= 0x01                       # the data end record's opcode
    damaged[defining(chunks).start + 29] ^= 0x02             # in the defining chunk's header
    reader = check(bytes(damaged), {f for c in chunks if c != defining(chunks) for f in c.fits})
    assert reader.problem and reader.missing == [defining(chunks).fits[0:1] + defining(chunks).fits[-1:]]


# ----------------------------------------------------------------------------- 4. one bad chunk
def test_4_five_flipped_bytes_in_the_first_frame_chunk_cost_its_frames_only(tmp_path, capsys):
    data, chunks, _ = good()
    first = defining(chunks)
    damaged = bytearray(data)
    for p in np.linspace(first.start + 60, first.end - 10, 5).astype(int):
        damaged[p] ^= 0xFF
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(damaged))
    assert main(["log", "info", str(path)]) == 0
    out, err = capsys.readouterr()
    assert f"{FRAMES - len(first.fits)} frames" in out.splitlines()[0]
    assert "damaged: a chunk that " in out
    assert f"missing: {len(first.fits)} frames, index {first.fits[0]}..{first.fits[-1]}" in out
    assert err.startswith("silpose: warning: ") and "damaged" in err and len(err.splitlines()) == 1
    with pytest.warns(LogWarning, match="damaged"):
        s = log_summary(path)
    assert s["missing"] == [[first.fits[0], first.fits[-1]]] and not s["truncated"]
    assert s["frames"] == FRAMES - len(first.fits) and s["stats"]["mean_iou"] == pytest.approx(0.9)


# ----------------------------------------------------------------------------- 7. a foreign MCAP
def foreign(path: Path, message: dict, encoding: str = "json") -> Path:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        schema = w.register_schema("other.Fit", "jsonschema", b"{}")
        channel = w.register_channel("/fit", encoding, schema)
        for i in range(3):
            w.add_message(channel, log_time=i, publish_time=i, sequence=i, data=json.dumps(message).encode())
        w.finish()
    return path


@pytest.mark.parametrize("message, encoding, said", [
    ({"frame": 1, "pose": [1, 2]}, "json", "'index' is a required property"),
    ({"index": 0, "param_names": ["a"], "params": ["x"]}, "json", "params/0: 'x' is not of type 'number'"),
    ({"index": 0}, "cbor", "is cbor, not json"),
])
def test_7_a_foreign_fit_topic_is_one_line_for_every_log_command(tmp_path, capsys, message, encoding, said):
    path = foreign(tmp_path / "foreign.mcap", message, encoding)
    for argv in (["info"], ["frames"], ["export"], ["render", "-o", str(tmp_path / "o.mp4")],
                 ["plot", "-o", str(tmp_path / "p.png")]):
        assert main(["log", argv[0], str(path), *argv[1:]]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("silpose: error: ") and len(err.splitlines()) == 1, err
        assert "/fit message of frame 0" in err and said in err, err


# ----------------------------------------------------------------------------- 9. truncated, every command
def test_9_every_log_command_warns_on_a_truncated_log(tmp_path, capsys):
    data, chunks, _ = good()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:chunks[-1].start + 100])  # in the middle of the last chunk
    kept = [f for c in chunks[:-1] for f in c.fits]
    for argv in (["info"], ["frames"], ["export", "-o", str(tmp_path / "e.csv")],
                 ["render", "-o", str(tmp_path / "r.mp4")], ["plot", "-o", str(tmp_path / "p.png")]):
        assert main(["log", argv[0], str(path), *argv[1:]]) == 0, argv
        out, err = capsys.readouterr()
        warned = [ln for ln in err.splitlines() if ln.startswith("silpose: warning: ")]
        assert len(warned) == 1 and "is truncated" in warned[0] and f"read {len(kept)} frames" in warned[0]
        assert "Traceback" not in err
    assert len((tmp_path / "e.csv").read_text().splitlines()) == 1 + len(kept)
