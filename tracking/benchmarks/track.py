"""Bench ``track``: the whole pipeline on the built-in demo, end to end, and its stages.

One :func:`~silpose.tracking.tracker.track` run over the demo (30 frames, 5
in quick mode) with every channel logged, read back from its run log: the
time per tracked frame and per stage (the first frame, the automatic start, is
reported apart), with the run's accuracy against the demo's truth. No peer
tracks from silhouettes in one call, so the rows stand alone.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from silpose.tracking.bench import Row, suite
from silpose.tracking.log import read_log
from silpose.tracking.tracker import track


def _row(task: str, size: str, times: list[float], **extra) -> Row:
    return Row("track", task, "silpose", size, median_ms=statistics.median(times), min_ms=min(times),
               max_ms=max(times), repeats=len(times), **extra)


@suite("track")
def bench_track(quick: bool) -> list[Row]:
    n = 5 if quick else 30
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        summary = track(None, path, frames=n, progress=False)
        fits = [f.fit for f in read_log(path)]
    size = f"demo {n} frames 640x480"
    start = sum(fits[0]["timings_ms"].values())
    tracked = [f for f in fits if f["mode"] == "track"]
    accuracy = {"fps": round(summary.fps, 3), "mean_iou": summary.mean_iou,
                "joint_2d_px": summary.joint_2d_px, "joint_3d_mm": summary.joint_3d_mm,
                "joint_angle_deg": summary.joint_angle_deg}
    rows = [_row("frame (tracked)", size, [sum(f["timings_ms"].values()) for f in tracked] or [start],
                 accuracy=accuracy, note=f"automatic start (frame 0, with compilation) {start:.0f} ms; "
                                         f"failures {summary.failures}, recoveries {summary.recoveries}")]
    for stage in fits[0]["timings_ms"]:
        rows.append(_row(f"stage {stage}", size, [f["timings_ms"][stage] for f in tracked or fits[:1]]))
    return rows
