"""Bench ``track``: the whole pipeline on the built-in demo, end to end, and its stages.

One :func:`~silpose.tracking.run.track` run over the demo (30 frames, 5
in quick mode) with every channel logged: the wall-clock time per tracked
frame (:attr:`Summary.frame_ms`, from the frame in hand to its record queued
in the log; the first frame, the automatic start, is reported apart; its fps
is frames over their summed time, restarts included) and,
from the run log, per stage, with the run's accuracy against the demo's
truth, in one view and in the demo's four. Stage "log" builds the frame's
record (the 3D scene, the errors against the truth; the overlays and
annotations go to the log's writer thread as functions, drawn there); "write"
is the rest of the frame's wall-clock time, handing the record to the log's
writer thread (which draws, encodes and writes it while the next frame is
tracked, and makes ``write_frame`` wait when it falls behind). "source" is the demo's own rendering of the frame, which a video
replaces by decoding. No peer tracks from silhouettes in one call, so the rows
stand alone.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from silpose.tracking.bench import Row, suite
from silpose.tracking.log import read_log
from silpose.tracking.run import track
from silpose.tracking.sources import open_source


def _row(task: str, size: str, times: list[float], **extra) -> Row:
    return Row("track", task, "silpose", size, median_ms=statistics.median(times), min_ms=min(times),
               max_ms=max(times), repeats=len(times), **extra)


#: The demo's views in the suite's runs: one, and the four calibrated cameras around the walker.
VIEWS = (1, 4)


@suite("track")
def bench_track(quick: bool) -> list[Row]:
    return [row for views in VIEWS for row in _track_rows(5 if quick else 30, views)]


def _track_rows(n: int, views: int) -> list[Row]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        summary = track(open_source(None, frames=n, views=views), path, progress=False)
        fits = [f.fit for f in read_log(path)]
    size = f"demo {n} frames 640x480" + (f", {views} views" if views > 1 else "")
    tracked = [i for i, f in enumerate(fits) if f["mode"] == "track"] or [0]
    frame = [summary.frame_ms[i] for i in tracked]
    accuracy = {"fps_tracked": round(1e3 * len(frame) / sum(frame), 2), "fps_run": round(summary.fps, 3),
                "mean_iou": summary.mean_iou, "joint_2d_px": summary.joint_2d_px,
                "joint_3d_mm": summary.joint_3d_mm, "joint_angle_deg": summary.joint_angle_deg}
    rows = [_row("frame (tracked)", size, frame, accuracy=accuracy,
                 note=f"automatic start (frame 0, with compilation) {summary.frame_ms[0]:.0f} ms; "
                      f"failures {summary.failures}, recoveries {summary.recoveries}")]
    for stage in fits[0]["timings_ms"]:
        rows.append(_row(f"stage {stage}", size, [fits[i]["timings_ms"][stage] for i in tracked]))
    rows.append(_row("stage write", size, [summary.frame_ms[i] - sum(fits[i]["timings_ms"].values())
                                            for i in tracked]))
    rows.append(_row("source (demo rendering)", size, [summary.source_ms[i] for i in tracked]))
    return rows
