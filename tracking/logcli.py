"""``silpose log info|frames|export|render|plot RUN.mcap``: look inside a run log.

Every command reads the log with :mod:`silpose.tracking.log`, so each works on
a truncated or damaged log too: each warns on stderr (``info`` also says how
many frames it recovered and which are missing), and each names a message that
does not fit its schema (a foreign MCAP) in one line. No output replaces the
log read, nor an existing file without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Iterable

from silpose.errors import UserError
from silpose.tracking.outputs import check_outputs

__all__ = ["register"]


def _num(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


# ----------------------------------------------------------------------------- info
def cmd_info(args) -> int:
    from .log import log_summary

    s = log_summary(args.run)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    span = s["time_span_s"]
    when = f" (index {s['first_index']}..{s['last_index']}), {span[0]:.3f}-{span[1]:.3f} s" if span else ""
    print(f"{s['path']}: {s['frames']} frames{when}")
    if s["truncated"]:
        print(f"truncated: {s['problem']}; recovered {s['frames']} complete frames")
    elif s["problem"]:
        print(f"damaged: {s['problem']}; recovered {s['frames']} complete frames")
    if s["missing_frames"]:
        print(f"missing: {s['missing_frames']} frames, index " + ", ".join(
            str(a) if a == b else f"{a}..{b}" for a, b in s["missing"]))
    print("channels:")
    for c in s["channels"]:
        print(f"  {c['topic']:<20} {c['schema']:<26} {c['messages']:>6}")
    st = s["stats"]
    statuses = ", ".join(f"{k} {v}" for k, v in st["status_counts"].items()) or "-"
    print("stats:")
    print(f"  mean IoU {_num(st['mean_iou'], '.3f')}, mean energy {_num(st['mean_energy'], '.4g')}, "
          f"mean iterations {_num(st['mean_iterations'], '.1f')}")
    print(f"  {_num(st['mean_ms'], '.1f')} ms/frame ({_num(st['processing_fps'], '.1f')} fps), "
          f"failures {st['failures']} of {s['frames']} (status: {statuses})")
    if st["mean_timings_ms"]:
        print("  mean ms by stage: " + ", ".join(
            f"{k} {_num(v, '.1f')}" for k, v in st["mean_timings_ms"].items()))
    print("config:")
    for k, v in (s["config"] or {}).items():
        print(f"  {k}: {v if isinstance(v, str) else json.dumps(v)}")
    return 0


# ----------------------------------------------------------------------------- frames
def cmd_frames(args) -> int:
    from .log import read_log

    frames = read_log(args.run)  # checks the file before the header goes out
    print(f"{'index':>6} {'time_s':>9} {'status':<14} {'iou':>6} {'energy':>11} {'iters':>5} {'ms':>8}")
    for f in frames:
        fit = f.fit
        ms = sum(fit["timings_ms"].values()) if fit.get("timings_ms") else None
        print(f"{f.index:>6} {f.time_s:>9.3f} {str(fit.get('status', '-')):<14} "
              f"{_num(fit.get('iou'), '.3f'):>6} {_num(fit.get('energy'), '.5g'):>11} "
              f"{_num(fit.get('iterations'), 'd'):>5} {_num(ms, '.1f'):>8}")
    return 0


# ----------------------------------------------------------------------------- export
def cmd_export(args) -> int:
    from .log.export import export

    if args.output:
        check_outputs([args.output], [args.run], overwrite=args.overwrite)

    result = export(args.run, args.format, units=args.units,
                    name=os.path.basename(args.output) if args.output else None)
    if args.output:  # written only once the whole export is in hand
        try:
            with open(args.output, "w", newline="") as out:
                out.write(result.text)
        except OSError as exc:
            raise UserError(f"cannot write {args.output!r}: {exc.strerror or exc}") from None
        units = f" ({result.units})" if result.units else ""
        print(f"wrote {result.frames} frames to {args.output}{units}", file=sys.stderr)
    else:
        sys.stdout.write(result.text)
    if result.interpolated:
        print(f"interpolated {len(result.interpolated)} frames without a good fit: "
              f"{', '.join(map(str, result.interpolated[:20]))}"
              f"{' ...' if len(result.interpolated) > 20 else ''}", file=sys.stderr)
    return 0


# ----------------------------------------------------------------------------- render
def _tile(images: list):
    """Images side by side, rows of ceil(sqrt(n)), the empty places black."""
    import cv2
    import numpy as np

    cols = math.ceil(math.sqrt(len(images)))
    h, w = images[0].shape[:2]
    grid = np.zeros((h * math.ceil(len(images) / cols), w * cols, 3), np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, cols)
        grid[r * h:(r + 1) * h, c * w:(c + 1) * w] = cv2.resize(img, (w, h)) if img.shape[:2] != (h, w) else img
    return grid


def cmd_render(args) -> int:
    import cv2
    from tqdm import tqdm

    from .log import log_summary, read_log, view_topic

    check_outputs([args.output], [args.run], overwrite=args.overwrite)
    s = log_summary(args.run)
    counts = {c["topic"]: c["messages"] for c in s["channels"]}
    views = [v.get("name") for v in (s["config"] or {}).get("views") or [{"name": "camera"}]]
    if args.view != "all":
        if args.view not in views:
            raise UserError(f"{args.run} has no view {args.view!r} (views: {', '.join(views)})")
        views = [args.view]
    n = min(counts.get(view_topic(v, "overlay"), 0) for v in views)
    if not n:
        topics = ", ".join(view_topic(v, "overlay") for v in views)
        raise UserError(f"{args.run} has no {topics} images (written with images off?)")
    span = s["time_span_s"][1] - s["time_span_s"][0]
    fps = args.fps or ((n - 1) / span if n > 1 and span > 0 else 25.0)  # plays in real time
    writer, size, written = None, None, 0
    frames = zip(*(read_log(args.run, images=["overlay"], view=v) for v in views))
    try:
        for fs in tqdm(frames, total=s["frames"], desc="render", unit="frame", disable=None):
            if any(f.overlay is None for f in fs):
                continue
            picture = _tile([f.overlay for f in fs])
            if writer is None:
                size = (picture.shape[1], picture.shape[0])
                writer = cv2.VideoWriter(args.output, cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
                if not writer.isOpened():
                    raise UserError(f"cannot write video {args.output!r}")
            if (picture.shape[1], picture.shape[0]) != size:
                raise UserError(f"frame {fs[0].index}: overlay is {picture.shape[1]}x{picture.shape[0]}, "
                                f"the first is {size[0]}x{size[1]}")
            writer.write(picture)
            written += 1
    finally:
        if writer is not None:
            writer.release()
    print(f"wrote {args.output} ({written} frames, {size[0]}x{size[1]}, {fps:.2f} fps, "
          f"{'view ' + views[0] if len(views) == 1 else f'{len(views)} views tiled'})")
    return 0


# ----------------------------------------------------------------------------- plot
def cmd_plot(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .log import read_log

    check_outputs([args.output], [args.run], overwrite=args.overwrite)
    fits = [(f.time_s, f.fit) for f in read_log(args.run)]
    if not fits:
        raise UserError(f"{args.run} has no frames to plot")
    t = [time for time, _ in fits]

    def series(key: str, sub: str | None = None) -> list:
        return [((fit.get(key) or {}).get(sub) if sub else fit.get(key)) for _, fit in fits]

    def names(key: str) -> Iterable[str]:
        return dict.fromkeys(k for _, fit in fits for k in (fit.get(key) or {}))

    fig, (ax_iou, ax_e, ax_ms) = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
    ax_iou.plot(t, [float("nan") if v is None else v for v in series("iou")], ".-")
    ax_iou.set_ylabel("IoU")
    ax_e.plot(t, series("energy"), ".-", label="total", color="k")
    for term in names("terms"):
        ax_e.plot(t, series("terms", term), ".-", label=term)
    ax_e.set_ylabel("energy")
    ax_e.legend(loc="best", fontsize="small")
    for stage in names("timings_ms"):
        ax_ms.plot(t, series("timings_ms", stage), ".-", label=stage)
    ax_ms.set_ylabel("ms")
    ax_ms.set_xlabel("time in the video (s)")
    if ax_ms.lines:
        ax_ms.legend(loc="best", fontsize="small")
    for ax in (ax_iou, ax_e, ax_ms):
        ax.grid(alpha=0.3)
    fig.suptitle(args.run)
    fig.tight_layout()
    try:
        fig.savefig(args.output, dpi=100)
    except OSError as exc:
        raise UserError(f"cannot write {args.output!r}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    print(f"wrote {args.output}")
    return 0


# ----------------------------------------------------------------------------- parser
def register(sub: argparse._SubParsersAction) -> None:
    """Add ``log`` and its subcommands to the ``silpose`` parser's subparsers."""
    p = sub.add_parser("log", help="inspect a run log (RUN.mcap)",
                       description="Inspect an MCAP run log; works on truncated logs too.")
    cmds = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)

    def add(name: str, func, help: str) -> argparse.ArgumentParser:
        q = cmds.add_parser(name, help=help, description=help)
        q.add_argument("run", metavar="RUN.mcap", help="run log")
        q.set_defaults(func=func)
        return q

    q = add("info", cmd_info, "frames, time span, channels, statistics and configuration")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    add("frames", cmd_frames, "one row per frame: index, time, status, IoU, energy, iterations, ms")
    q = add("export", cmd_export, "poses and metrics as CSV or JSON, motion as BVH or TRC "
                                  "(columns: docs/OUTPUTS.md)")
    q.add_argument("--format", choices=("csv", "json", "bvh", "trc"), default="csv",
                   help="csv/json: a row per frame; bvh: skeleton animation; trc: joint markers")
    q.add_argument("--units", choices=("mm", "cm", "m"),
                   help="length unit of bvh (default cm) and trc (default mm)")
    q.add_argument("-o", "--output", metavar="FILE", help="output file; default standard output")
    q.add_argument("--overwrite", action="store_true", help="replace the output if it exists")
    q = add("render", cmd_render, "an overlay video (mp4) from the logged overlay images")
    q.add_argument("-o", "--output", default="overlay.mp4", metavar="FILE.mp4")
    q.add_argument("--view", default="all", metavar="NAME", help="the view drawn; default all, tiled")
    q.add_argument("--fps", type=float, help="frame rate; default from the frame times")
    q.add_argument("--overwrite", action="store_true", help="replace the output if it exists")
    q = add("plot", cmd_plot, "IoU, energies and timings over time, as an image")
    q.add_argument("-o", "--output", default="metrics.png", metavar="FILE.png")
    q.add_argument("--overwrite", action="store_true", help="replace the output if it exists")
