"""``silpose batch``: many sequences at once, one Ray task per sequence.

Tracking is stateful within a sequence and independent across sequences, so
the unit of work is one sequence: :func:`track_sequence` runs
:func:`~silpose.tracking.run.track` on it into ``OUTDIR/<name>.mcap``.
:func:`run_batch` spreads the sequences over Ray (a local instance with one
worker per core by default, or a running cluster at ``address``), each task
pinned to one thread for Taichi and BLAS (:data:`THREAD_ENV`) so that workers
do not fight over the cores. Without Ray installed it runs them one after
another in this process, and says so.

Sources (:func:`discover`): video files, image folders, globs, a ``.txt``
file listing sources (one a line, ``#`` comments, paths relative to the
list), ``mocap:CLIP`` and ``demo`` (the built-in demo). Each gets a log name
from its file or folder name; names that collide get ``-2``, ``-3``, ... in
the order the sources are given, so the same command names them alike.

Resumable: a sequence whose log is complete (not truncated, the same
``start``/``frames`` in its ``/config``, the source's frame count where it is
known) is skipped; any other log is redone in place. A sequence that fails
becomes a ``failed`` row with its error and the others go on; Ray's task
retries (``retries``) cover a worker that dies. ``OUTDIR/summary.csv`` and
``summary.json`` (one row per sequence, :data:`FIELDS`) are rewritten as each
sequence finishes. Ctrl-C cancels the running tasks (each closes its log, so
every frame tracked so far is readable and the log is redone next time) and
leaves every finished log complete.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import re
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from silpose.errors import UserError

__all__ = ["FIELDS", "THREAD_ENV", "Sequence", "discover", "register", "run_batch", "track_sequence"]

#: Environment of every Ray task: one thread for Taichi (``SILPOSE_THREADS``), OpenMP and OpenBLAS.
THREAD_ENV = {"SILPOSE_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
#: Columns of ``summary.csv`` (the keys of every row of ``summary.json``).
FIELDS = ("name", "source", "status", "error", "frames", "mean_iou", "failures", "recoveries", "fps",
          "seconds", "joint_2d_px", "joint_3d_mm", "joint_angle_deg", "log")
#: Seconds the cancelled tasks get to close their logs after a Ctrl-C.
CANCEL_GRACE_S = 10.0
_GLOB_CHARS = re.compile(r"[*?[]")


@dataclass(frozen=True)
class Sequence:
    """One sequence of a batch: its log's ``name``, the ``source`` as given to
    :func:`~silpose.tracking.sources.open_source` (``"demo"`` for the demo) and
    the ``output`` log path."""

    name: str
    source: str
    output: str


# ----------------------------------------------------------------------------- discovery
def discover(sources, outdir) -> list[Sequence]:
    """The sequences named by ``sources``, each with a unique log in ``outdir``.

    Parameters
    ----------
    sources : iterable of str
        Video files, image folders, globs, ``.txt`` lists of sources,
        ``mocap:CLIP`` or ``demo``. A source named twice is tracked once.
    outdir : path
        Where the logs go (``<name>.mcap``).

    Raises
    ------
    UserError
        A path that does not exist, a glob that matches nothing, no sources.

    Examples
    --------
    >>> [s.name for s in discover(["demo", "mocap:walk", "demo"], "out")]
    ['demo', 'mocap-walk']
    """
    specs: list[str] = []
    for arg in sources:
        specs.extend(_expand(os.fspath(arg), ()))
    specs = list(dict.fromkeys(specs))
    if not specs:
        raise UserError("sources is empty: give video files, image folders, globs, lists, mocap:CLIP "
                        "or demo", param="sources")
    taken: set[str] = set()
    out = []
    for spec in specs:
        name = base = _base_name(spec)
        k = 1
        while name.casefold() in taken:
            k += 1
            name = f"{base}-{k}"
        taken.add(name.casefold())
        out.append(Sequence(name, spec, os.path.abspath(os.path.join(outdir, name + ".mcap"))))
    return out


def _expand(arg: str, lists: tuple) -> list[str]:
    """One source argument as the sources it stands for (absolute paths)."""
    if arg == "demo" or arg.startswith("mocap:"):
        return [arg]
    path = Path(arg)
    if path.is_file() and path.suffix.lower() == ".txt":
        if path.resolve() in lists:
            raise UserError(f"source list {path} includes itself")
        out = []
        for line in path.read_text().splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                item = line if line == "demo" or line.startswith("mocap:") else str(path.parent / line)
                out.extend(_expand(item, (*lists, path.resolve())))
        return out
    if path.exists():
        return [str(path.resolve())]
    if _GLOB_CHARS.search(arg):
        from .sources import natural_key

        matches = sorted(glob.glob(arg, recursive=True), key=natural_key)
        if not matches:
            raise UserError(f"no sources match {arg}")
        return [s for m in matches for s in _expand(m, lists)]
    raise UserError(f"no such source: {arg} (not a file, folder, glob match, demo or mocap:CLIP)")


def _base_name(spec: str) -> str:
    """A log name from a source: the file's stem, the folder's name, ``demo``, ``mocap-CLIP``."""
    if spec == "demo":
        return "demo"
    path = Path(spec)
    raw = spec.replace(":", "-") if spec.startswith("mocap:") else (path.name if path.is_dir() else path.stem)
    return re.sub(r"[^A-Za-z0-9._-]+", "_", raw).strip("._") or "sequence"


# ----------------------------------------------------------------------------- one sequence
def _row(seq: Sequence, status: str, **values) -> dict:
    row = dict.fromkeys(FIELDS)
    row.update(name=seq.name, source=seq.source, status=status, log=seq.output, **values)
    return row


def track_sequence(seq: Sequence, options: dict) -> dict:
    """Track one sequence into its log; its summary row, ``ok`` or ``failed`` with the error.

    ``options`` are passed to :func:`~silpose.tracking.run.track`
    (``frames``, ``start``, ``images``, ``image_every``, ``camera``,
    ``config``). The log is replaced where it exists (``overwrite``): the batch
    tracks only into logs it found incomplete. This is the body of the Ray task.
    """
    from . import track

    try:
        s = track(None if seq.source == "demo" else seq.source, seq.output, progress=False, overwrite=True,
                  **options)
    except UserError as exc:
        return _row(seq, "failed", error=str(exc))
    except Exception as exc:  # a bug in one sequence must not stop the batch: its row says what
        return _row(seq, "failed", error=f"{type(exc).__name__}: {exc}".splitlines()[0])
    return _row(seq, "ok", frames=s.frames, mean_iou=s.mean_iou, failures=s.failures,
                recoveries=s.recoveries, fps=s.fps, seconds=s.seconds, joint_2d_px=s.joint_2d_px,
                joint_3d_mm=s.joint_3d_mm, joint_angle_deg=s.joint_angle_deg)


def _expected_frames(seq: Sequence, start: int, frames: int | None) -> int | None:
    """The source's frame count in the range (None: unknown); raises UserError if it does not open."""
    from .sources import open_source

    source = open_source(None if seq.source == "demo" else seq.source, start=start, frames=frames)
    try:
        return len(source)
    except TypeError:
        return None


def _finished(seq: Sequence, start: int, frames: int | None, previous: dict) -> dict | None:
    """The ``skipped`` row of a sequence whose log is complete, else None (to be tracked)."""
    from .log import log_summary, read_log

    if not os.path.isfile(seq.output):
        return None
    try:
        with warnings.catch_warnings():  # a truncated log is no news here: it is tracked again
            warnings.simplefilter("ignore")
            s = log_summary(seq.output)
        run = (s["config"] or {}).get("run", {})
        if s["truncated"] or run.get("start") != start or run.get("frames") != frames:
            return None
        expected = _expected_frames(seq, start, frames)
    except (UserError, ValueError, OSError):  # not a log, or the source no longer opens: track it
        return None
    if expected is not None and s["frames"] != expected:
        return None
    st = s["stats"]
    errors = {}
    if any(c["topic"] == "/ground_truth" for c in s["channels"]):
        got = [f.ground_truth["errors"] for f in read_log(seq.output)
               if f.ground_truth and f.ground_truth.get("errors")]
        errors = {k: sum(e[k] for e in got) / len(got) for k in got[0]} if got else {}
    before = previous.get(seq.output) or {}
    timing = {k: before.get(k) for k in ("fps", "seconds")} if before.get("frames") == s["frames"] else {}
    return _row(seq, "skipped", frames=s["frames"], mean_iou=st["mean_iou"], failures=st["failures"],
                recoveries=st["status_counts"].get("recovered", 0), **timing,
                **{k: errors.get(k) for k in ("joint_2d_px", "joint_3d_mm", "joint_angle_deg")})


# ----------------------------------------------------------------------------- the summary
class _Results:
    """The rows so far, the progress bar, and ``summary.csv`` / ``summary.json`` kept current."""

    def __init__(self, seqs: list[Sequence], outdir: Path, mode: str, progress: bool):
        from tqdm import tqdm

        self.seqs, self.outdir, self.mode = seqs, outdir, mode
        self.rows: dict[str, dict] = {}
        self.frames, self.t0 = 0, time.perf_counter()
        self.bar = tqdm(total=len(seqs), unit="seq", desc="batch", disable=not progress,
                        file=sys.stderr, dynamic_ncols=True)

    def add(self, row: dict) -> None:
        self.rows[row["name"]] = row
        if row["status"] == "ok":
            self.frames += row["frames"]
        elapsed = time.perf_counter() - self.t0
        self.bar.set_postfix(frames=self.frames, fps=f"{self.frames / elapsed:.2f}", refresh=False)
        self.bar.update(1)
        self.write()

    def ordered(self) -> list[dict]:
        return [self.rows[s.name] for s in self.seqs if s.name in self.rows]

    def write(self) -> None:
        rows = self.ordered()
        report = {"mode": self.mode, "frames_tracked": self.frames,
                  "seconds": time.perf_counter() - self.t0, "sequences": rows}
        _replace(self.outdir / "summary.json", lambda fh: json.dump(report, fh, indent=2))

        def table(fh):
            w = csv.DictWriter(fh, FIELDS)
            w.writeheader()
            w.writerows(rows)

        _replace(self.outdir / "summary.csv", table)


def _replace(path: Path, write) -> None:
    """Write ``path`` through a temporary file, so a reader never sees half of it."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        write(fh)
    os.replace(tmp, path)


def _previous_rows(outdir: Path) -> dict:
    """The rows of an earlier run's ``summary.json`` by log path (for the timing of skipped ones)."""
    try:
        return {r["log"]: r for r in json.loads((outdir / "summary.json").read_text())["sequences"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


# ----------------------------------------------------------------------------- the run
def _interrupted(seq: Sequence) -> dict:
    return _row(seq, "failed", error="interrupted (Ctrl-C); its log is redone next time")


def _run_here(todo: list[Sequence], options: dict, results: _Results) -> None:
    for k, seq in enumerate(todo):
        try:
            results.add(track_sequence(seq, options))
        except KeyboardInterrupt:
            for rest in todo[k:]:
                results.add(_interrupted(rest))
            raise


def _run_ray(ray, todo: list[Sequence], options: dict, results: _Results, limit: int,
             retries: int) -> None:
    """One task per sequence, at most ``limit`` in flight; rows as they finish."""
    task = ray.remote(num_cpus=1, max_retries=retries,
                      runtime_env={"env_vars": dict(THREAD_ENV)})(track_sequence)
    queue, running = list(todo), {}
    try:
        while queue or running:
            while queue and len(running) < limit:
                seq = queue.pop(0)
                running[task.remote(seq, options)] = seq
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                seq = running.pop(ref)
                try:
                    results.add(ray.get(ref))
                except ray.exceptions.RayError as exc:  # the worker died more than `retries` times
                    results.add(_row(seq, "failed", error=f"{type(exc).__name__}: {exc}".splitlines()[0]))
    except KeyboardInterrupt:
        for ref in running:
            ray.cancel(ref)  # a KeyboardInterrupt in the task: track closes its log
        if running:
            ray.wait(list(running), num_returns=len(running), timeout=CANCEL_GRACE_S)
        for seq in [*running.values(), *queue]:
            results.add(_interrupted(seq))
        raise


def _check(start, frames, image_every, workers, retries) -> None:
    whole = lambda v: isinstance(v, int) and not isinstance(v, bool)  # noqa: E731
    if not whole(start) or start < 0:
        raise UserError(f"start must be a whole number >= 0, got {start!r}", param="start")
    if frames is not None and (not whole(frames) or frames < 1):
        raise UserError(f"frames must be a whole number >= 1, got {frames!r}", param="frames")
    if not whole(image_every) or image_every < 1:
        raise UserError(f"image_every must be a whole number >= 1, got {image_every!r}", param="image_every")
    if workers is not None and (not whole(workers) or workers < 1):
        raise UserError(f"workers must be a whole number >= 1, got {workers!r}", param="workers")
    if not whole(retries) or retries < 0:
        raise UserError(f"retries must be a whole number >= 0, got {retries!r}", param="retries")


def run_batch(sources, outdir, *, workers: int | None = None, address: str | None = None,
              frames: int | None = None, start: int = 0, images: bool = True, image_every: int = 1,
              camera=None, config=None, retries: int = 3, progress: bool = True,
              use_ray: bool | None = None) -> list[dict]:
    """Track every sequence of ``sources`` into ``outdir``; the summary rows, in source order.

    Parameters
    ----------
    sources
        As for :func:`discover`, or a list of :class:`Sequence`.
    outdir
        Folder of the logs and of ``summary.csv`` / ``summary.json`` (created).
    workers
        Tasks at once: the local Ray's ``num_cpus`` (default: the cores); on a
        cluster, or a Ray already initialised, at most this many in flight
        (default: its CPUs).
    address
        A running Ray cluster to join (``ray.init(address=...)``).
    frames, start, images, image_every, camera, config
        As for :func:`~silpose.tracking.run.track`, for every sequence.
    retries
        Ray's ``max_retries`` of a task whose worker dies.
    use_ray
        None: Ray where installed, else in this process one after another;
        False: in this process.

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C, after cancelling the running tasks and writing the summary.
    """
    _check(start, frames, image_every, workers, retries)
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"the output folder {outdir} is a file")
    sources = list(sources)
    seqs = sources if sources and all(isinstance(s, Sequence) for s in sources) else discover(sources, outdir)
    ray = None
    if use_ray is not False:
        try:
            import ray
        except ImportError:
            if address or use_ray:
                raise UserError("Ray is not installed (pip install 'silpose[batch]')") from None
            print(f"batch: Ray is not installed (pip install 'silpose[batch]'); tracking the {len(seqs)} "
                  "sequences one after another in this process", file=sys.stderr)
    outdir.mkdir(parents=True, exist_ok=True)
    previous = _previous_rows(outdir)
    if isinstance(camera, (str, os.PathLike)):
        camera = os.path.abspath(camera)  # the workers' folder is not ours
    options = dict(frames=frames, start=start, images=images, image_every=image_every, camera=camera)
    if config is not None:
        options["config"] = config
    results = _Results(seqs, outdir, "ray" if ray else "in-process", progress)
    todo = []
    for seq in seqs:
        row = _finished(seq, start, frames, previous)
        if row:
            results.add(row)
        else:
            todo.append(seq)
    try:
        if ray is None:
            _run_here(todo, options, results)
        elif todo:
            own = not ray.is_initialized()
            if own:
                ray.init(address=address, num_cpus=None if address else (workers or os.cpu_count()),
                         log_to_driver=False)
            try:
                limit = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
                _run_ray(ray, todo, options, results, limit, retries)
            finally:
                if own:
                    ray.shutdown()
    finally:
        results.bar.close()
        results.write()
    return results.ordered()


# ----------------------------------------------------------------------------- command line
def cmd_batch(args) -> int:
    rows = run_batch(args.sources, args.output, workers=args.workers, address=args.address,
                     frames=args.frames, start=args.start, images=not args.no_images,
                     image_every=args.image_every, camera=args.camera, retries=args.retries)
    counts = {k: sum(r["status"] == k for r in rows) for k in ("ok", "skipped", "failed")}
    print(f"{len(rows)} sequences: {counts['ok']} tracked, {counts['skipped']} skipped (complete), "
          f"{counts['failed']} failed; summary in {Path(args.output) / 'summary.csv'}")
    for r in rows:
        if r["status"] == "failed":
            print(f"  failed: {r['name']} ({r['source']}): {r['error']}")
    return 1 if counts["failed"] else 0


def register(sub) -> None:
    """Add ``silpose batch`` to the ``silpose`` subcommands (an argparse subparsers object)."""
    p = sub.add_parser("batch", help="track many sequences at once, one Ray task per sequence",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Track many sequences, one Ray task per sequence (local Ray by default, "
                       "a cluster with --address;\nwithout Ray installed, one after another). Complete logs "
                       "are skipped, so a rerun resumes.")
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="video file, image folder, glob, .txt list "
                   "of sources, mocap:CLIP, or demo")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR",
                   help="folder of the logs (<name>.mcap) and summary.csv / summary.json")
    p.add_argument("--workers", type=int, metavar="N", help="sequences at once (default: the cores, or "
                   "the cluster's CPUs)")
    p.add_argument("--address", metavar="ADDR", help="join a running Ray cluster (e.g. head:6379 or auto)")
    p.add_argument("--retries", type=int, default=3, metavar="N", help="retries of a sequence whose worker "
                   "dies (default 3)")
    p.add_argument("--frames", type=int, metavar="N", help="track at most N frames of each")
    p.add_argument("--start", type=int, default=0, metavar="K", help="first frame index of each")
    p.add_argument("--no-images", action="store_true", help="leave the image channels out of the logs")
    p.add_argument("--image-every", type=int, default=1, metavar="K", help="log images every K-th frame")
    p.add_argument("--camera", metavar="CAM.json", help="camera of every sequence; default each source's "
                   "own, else the default look-at camera")
    p.set_defaults(func=cmd_batch)
