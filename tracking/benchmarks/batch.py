"""Bench ``batch``: sequences spread over Ray workers against the same ones one after another.

Four demo sequences of 20 frames (5 in quick mode), logged without images,
run three times in one go: one after another in this process (Taichi on
every core, its kernels compiled beforehand by a 2-frame warm-up); as a batch
on a fresh local Ray with 2 workers, one thread each
(:data:`~silpose.tracking.batch.THREAD_ENV`), its time counting Ray's start
(also given apart) and each fresh worker's Taichi compilation, as a real run
pays them ("cold"); and again on the same, compiled workers ("warm"). Each
row gives the per-sequence fps (frames over the sequence's own tracking time,
mean of the four) and the total fps (all frames over the wall-clock time);
``speed_up`` is the one-after-another time over the batch's.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from silpose.tracking.batch import Sequence, run_batch
from silpose.tracking.bench import Row, Skip, suite

SEQUENCES = 4
WORKERS = 2


def _sequences(folder: Path) -> list[Sequence]:
    return [Sequence(f"demo-{k}", "demo", str(folder / f"demo-{k}.mcap")) for k in range(SEQUENCES)]


def _row(impl: str, size: str, seconds: float, rows: list[dict], **extra) -> Row:
    failed = [r["name"] for r in rows if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"bench batch: sequences {failed} did not track: {rows[0]['error']}")
    frames = sum(r["frames"] for r in rows)
    accuracy = {"fps_per_sequence": round(statistics.mean(r["fps"] for r in rows), 3),
                "fps_total": round(frames / seconds, 3),
                "mean_iou": round(statistics.mean(r["mean_iou"] for r in rows), 4)}
    accuracy.update(extra.pop("accuracy", {}))
    return Row("batch", f"{SEQUENCES} sequences", impl, size, median_ms=1e3 * seconds, min_ms=1e3 * seconds,
               max_ms=1e3 * seconds, repeats=1, accuracy=accuracy, **extra)


@suite("batch")
def bench_batch(quick: bool) -> list[Row]:
    try:
        import ray
    except ImportError:
        raise Skip("ray is not installed (pip install 'silpose[batch]')") from None
    from silpose.kernels import runtime

    frames = 5 if quick else 20
    size = f"demo {frames} frames 640x480, no images"
    options = dict(frames=frames, images=False, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_batch(_sequences(tmp / "warm-up")[:1], tmp / "warm-up", frames=2, images=False, progress=False,
                  use_ray=False)
        t = time.perf_counter()
        serial = run_batch(_sequences(tmp / "serial"), tmp / "serial", use_ray=False, **options)
        serial_s = time.perf_counter() - t
        if ray.is_initialized():
            raise Skip("Ray is already running in this process; the batch needs its own local one")
        t = time.perf_counter()
        ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False)
        start_s = time.perf_counter() - t
        try:
            cold = run_batch(_sequences(tmp / "cold"), tmp / "cold", workers=WORKERS, **options)
            cold_s = time.perf_counter() - t
            t = time.perf_counter()
            warm = run_batch(_sequences(tmp / "warm"), tmp / "warm", workers=WORKERS, **options)
            warm_s = time.perf_counter() - t
        finally:
            ray.shutdown()
    load = f", load average {os.getloadavg()[0]:.1f} at the end" if hasattr(os, "getloadavg") else ""
    impl = f"ray batch, {WORKERS} workers x 1 thread"
    rows = [_row(f"{impl}, cold", size, cold_s, cold,
                 accuracy={"speed_up": round(serial_s / cold_s, 3), "ray_start_s": round(start_s, 2)},
                 ratio_to={"one after another": round(cold_s / serial_s, 3)},
                 note=f"incl. Ray's start and each fresh worker's compilation; {os.cpu_count()} cores{load}"),
            _row(f"{impl}, warm", size, warm_s, warm, accuracy={"speed_up": round(serial_s / warm_s, 3)},
                 ratio_to={"one after another": round(warm_s / serial_s, 3)},
                 note="the same workers again, kernels compiled"),
            _row(f"one after another, in-process, {runtime.threads()} threads", size, serial_s, serial,
                 note="kernels compiled beforehand")]
    return rows
