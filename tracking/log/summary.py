"""Counts and statistics of a run log: what ``silpose log info`` prints."""

from __future__ import annotations

import os

import numpy as np

from .reader import LogReader
from .schema import FAILURE_STATUSES

__all__ = ["log_summary"]


def _mean(values: list) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def log_summary(path: str | os.PathLike) -> dict:
    """Counts and statistics of a run log, complete or truncated.

    Returns a dict with ``path``, ``frames`` (complete frames in the file),
    ``first_index``/``last_index``, ``time_span_s`` ``[first, last]``,
    ``truncated`` (no intact footer), ``damage`` (the stretches skipped: ``start``,
    ``end``, ``reason``), ``missing`` (``[first, last]`` index ranges of the frames
    lost), ``missing_frames`` (their number) and ``problem`` (all that, in words, or
    ``None``), ``channels`` (``topic``, ``schema``,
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
        "damage": [{"start": d.start, "end": d.end, "reason": d.reason} for d in reader.damage],
        "missing": [list(m) for m in reader.missing],
        "missing_frames": sum(b - a + 1 for a, b in reader.missing),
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
