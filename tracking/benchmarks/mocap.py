"""Bench ``mocap``: the tracker's accuracy on captured human motion, the project's accuracy benchmark.

One :func:`~silpose.tracking.run.track` run per clip and view count over a
:class:`~silpose.tracking.mocap.MocapSource` (60 frames, 8 in quick mode; a
clip that does not loop plays at most its own length), scored by
:func:`~silpose.engine.metrics.sequence_summary` on the 15 evaluation joints:
MPJPE and PA-MPJPE (mm), 2D joint error (px), joint-angle error (°), IoU,
failures (runs of frames over 150 mm), frames to recover, drift. ``fps`` is
tracked frames per second of wall-clock time, the first (automatic start,
with compilation) excluded. The retarget's own residual is in the note: the
truth follows the clip only that well.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from silpose.engine import BodyModel
from silpose.engine.metrics import angle_errors, eval_joints, sequence_summary
from silpose.tracking.bench import Row, suite
from silpose.tracking.log import read_log

CLIPS = ("walk", "run", "jump", "kick", "punch", "dance_a", "dance_b", "spin")
VIEWS = (1, 4)


def score(source, path, frames: int) -> tuple[dict, str]:
    """Track ``source`` into ``path`` and score the run against its truth: (accuracy, note)."""
    from silpose.tracking.run import track

    t0 = time.perf_counter()
    summary = track(source, path, progress=False, images=False)
    seconds = time.perf_counter() - t0
    model = BodyModel.default()
    rows = eval_joints(model)
    est, true, est2, true2, ang, ious = [], [], [], [], [], []
    cam = source.camera
    for rec in read_log(path):
        x_true = np.asarray(rec.ground_truth["params"])
        j_true = np.asarray(rec.ground_truth["joints"])[rows]
        x = np.asarray(rec.fit["params"]) if rec.fit["params"] else None
        j = model.joint_positions(x)[rows] if x is not None else np.full_like(j_true, np.inf)
        est.append(j)
        true.append(j_true)
        est2.append(cam.project(j).xy if x is not None else np.full((len(rows), 2), np.inf))
        true2.append(cam.project(j_true).xy)
        ang.append(angle_errors(model, x, x_true) if x is not None else np.nan)
        ious.append(rec.fit["iou"] if rec.fit["iou"] is not None else 0.0)
    acc = sequence_summary(np.array(est), np.array(true), est_2d=np.array(est2), truth_2d=np.array(true2),
                           angle_deg=np.array(ang), ious=np.array(ious))
    ms = summary.frame_ms[1:] or summary.frame_ms
    acc["fps"] = round(1e3 * len(ms) / sum(ms), 3)
    acc["frames"] = summary.frames
    acc = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in acc.items()}
    note = (f"{source.retarget.report()}; tracker failures {summary.failures}, restarts {summary.starts}; "
            f"{seconds:.0f} s")
    return acc, note


@suite("mocap")
def bench_mocap(quick: bool) -> list[Row]:
    from silpose.tracking.mocap import MocapSource

    n = 8 if quick else 60
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in CLIPS[:2] if quick else CLIPS:
            for views in VIEWS:
                source = MocapSource(clip, views, frames=n)
                acc, note = score(source, Path(tmp) / f"{clip}-{views}.mcap", n)
                out.append(Row("mocap", clip, "silpose", f"{views} view{'s' * (views > 1)}, {len(source)} frames "
                               f"{source.size[0]}x{source.size[1]}", accuracy=acc, note=note))
    return out
