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


def score(source, path, frames: int, config=None) -> tuple[dict, str]:
    """Track ``source`` into ``path`` and score the run against its truth: (accuracy, note)."""
    from silpose.tracking.log.export import with_bodies
    from silpose.tracking.run import track
    from silpose.tracking.tracker import TrackerConfig

    t0 = time.perf_counter()
    summary = track(source, path, progress=False, images=False, config=config or TrackerConfig())
    seconds = time.perf_counter() - t0
    model = BodyModel.default()
    rows = eval_joints(model)
    est, true, est2, true2, ang, ious = [], [], [], [], [], []
    cam = source.camera
    for rec, fitted in with_bodies(read_log(path), model):   # joints of the body fitted (its size)
        x_true = np.asarray(rec.ground_truth["params"])
        j_true = np.asarray(rec.ground_truth["joints"])[rows]
        x = np.asarray(rec.fit["params"]) if rec.fit["params"] else None
        j = fitted.joint_positions(x)[rows] if x is not None else np.full_like(j_true, np.inf)
        est.append(j)
        true.append(j_true)
        est2.append(cam.project(j).xy if x is not None else np.full((len(rows), 2), np.inf))
        true2.append(cam.project(j_true).xy)
        ang.append(angle_errors(fitted, x, x_true) if x is not None else np.nan)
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


def rows(clips=CLIPS, views=VIEWS, frames: int = 60, config=None, subjects=(0,)) -> list[Row]:
    """One row per clip, view count and subject, each a fresh tracking run of ``frames`` frames
    (with the tracker's ``config``, default :class:`~silpose.tracking.tracker.TrackerConfig`).

    ``subjects`` are seeds of :class:`~silpose.tracking.mocap.MocapSource`: each another body
    and other noise. A track is chaotic (a change that leaves most clips alone moves one by tens
    of millimetres), so comparisons want several subjects (:func:`subjects_table`).
    """
    from silpose.tracking.mocap import MocapSource

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in clips:
            for n_views in views:
                for subject in subjects:
                    source = MocapSource(clip, n_views, frames=frames, seed=subject)
                    acc, note = score(source, Path(tmp) / f"{clip}-{n_views}-{subject}.mcap", frames, config)
                    acc["subject"] = int(subject)
                    out.append(Row("mocap", clip, "silpose", f"{n_views} view{'s' * (n_views > 1)}, {len(source)} "
                                   f"frames {source.size[0]}x{source.size[1]}", accuracy=acc, note=note))
    return out


def subjects_table(results: list[Row]) -> str:
    """MPJPE (mm) per clip and subject, with the mean over subjects, one table per view count,
    and a last row of the means over the clips.

    Examples
    --------
    >>> from silpose.tracking.bench import Row
    >>> found = [Row("mocap", clip, "silpose", "4 views, 60 frames 640x480", accuracy={"mpjpe_mm": mm, "subject": k})
    ...          for clip, k, mm in (("walk", 0, 20.0), ("walk", 1, 30.0), ("run", 0, 50.0), ("run", 1, 70.0))]
    >>> print(subjects_table(found))
    | 4 views | subject 0 | subject 1 | mean |
    |---|---|---|---|
    | walk | 20.0 | 30.0 | 25.0 |
    | run | 50.0 | 70.0 | 60.0 |
    | mean | 35.0 | 50.0 | 42.5 |
    """
    lines = []
    for views in dict.fromkeys(r.size.split(",")[0] for r in results):
        mine = [r for r in results if r.size.split(",")[0] == views]
        subjects = sorted({r.accuracy["subject"] for r in mine})
        clips = list(dict.fromkeys(r.task for r in mine))
        mm = {(r.task, r.accuracy["subject"]): r.accuracy["mpjpe_mm"] for r in mine}
        grid = np.array([[mm.get((c, k), np.nan) for k in subjects] for c in clips])
        lines += [f"| {views} | " + " | ".join(f"subject {k}" for k in subjects) + " | mean |",
                  "|---|" + "---|" * (len(subjects) + 1)]
        for clip, row in zip(clips, grid):
            lines.append(f"| {clip} | " + " | ".join(f"{v:.1f}" for v in row) + f" | {np.mean(row):.1f} |")
        means = grid.mean(axis=0)
        lines.append("| mean | " + " | ".join(f"{v:.1f}" for v in means) + f" | {grid.mean():.1f} |")
        lines.append("")
    return "\n".join(lines).rstrip()


@suite("mocap", opt_in=True)
def bench_mocap(quick: bool) -> list[Row]:
    return rows(CLIPS[:2], VIEWS, 8) if quick else rows()


def table(results: list[Row]) -> str:
    """The rows as the markdown table of docs/BENCHMARKS.md."""
    keys = ("mpjpe_mm", "pa_mpjpe_mm", "joint_2d_px", "joint_angle_deg", "iou", "no_pose", "failures",
            "unrecovered", "drift", "fps")
    lines = ["| clip | views, frames | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for r in results:
        subject = r.accuracy.get("subject", 0)
        lines.append(f"| {r.task} | {r.size.split(' 640')[0]}{f', subject {subject}' if subject else ''} | "
                     + " | ".join(str(r.accuracy.get(k, "–")) for k in keys) + " |")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m silpose.tracking.benchmarks.mocap --views 1 --frames 30 --json out.json
    import argparse
    import json
    from dataclasses import asdict

    parser = argparse.ArgumentParser(description="the mocap accuracy benchmark, a clip and view count a row")
    parser.add_argument("--clips", default=",".join(CLIPS))
    parser.add_argument("--views", default="1,4")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--subjects", default="0", help="seeds of the subjects played, e.g. 0,1,2,3")
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="a TrackerConfig field for an ablation (a Python literal), e.g. reference=False")
    args = parser.parse_args()
    import ast

    from silpose.tracking.tracker import TrackerConfig

    config = TrackerConfig(**{k: ast.literal_eval(v) for k, v in (s.split("=", 1) for s in args.set)})
    found = rows(args.clips.split(","), [int(v) for v in args.views.split(",")], args.frames, config,
                 [int(v) for v in args.subjects.split(",")])
    print(table(found))
    print()
    print(subjects_table(found))
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in found], indent=1))
