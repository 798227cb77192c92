"""Bench ``soak`` (opt-in): a long demo run at a steady memory, and a complete log.

:func:`~silpose.tracking.run.track` over 2,000 demo frames (300 in quick mode)
with the image channels off, as ``silpose track --frames 2000 --no-images``
would. The resident set size (``VmRSS``) is sampled as each frame is handed
to the tracker; after a warm-up of :data:`WARMUP` frames (compilation, caches,
the log's first chunks) it must stay within :data:`MAX_GROWTH` of its value
then. The log must hold every frame, in order, and end with its footer. Too
long for the default run: ``silpose bench --suite soak``.
"""

from __future__ import annotations

import resource
import statistics
import sys
import tempfile
from pathlib import Path

from silpose.tracking.bench import Row, suite
from silpose.tracking.demo import DemoSource
from silpose.tracking.log import log_summary
from silpose.tracking.run import track

#: Frames before the reference resident size is taken.
WARMUP = 100
#: Largest allowed growth of the resident size past the warm-up, as a fraction.
MAX_GROWTH = 0.10


def resident_mib() -> float:
    """The process's resident set size now, MiB (Linux ``/proc``; else the peak so far)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024


class SampledSource:
    """A source that records the resident size as each of its frames is handed out."""

    def __init__(self, source):
        self._source = source
        self.rss_mib: list[float] = []

    def __getattr__(self, name):  # name, fps, size, camera, background, truth, ...
        return getattr(self._source, name)

    def __len__(self) -> int:
        return len(self._source)

    def __iter__(self):
        for frame in self._source:
            self.rss_mib.append(resident_mib())
            yield frame


@suite("soak", opt_in=True)
def bench_soak(quick: bool) -> list[Row]:
    n = 300 if quick else 2000
    source = SampledSource(DemoSource(frames=n))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "soak.mcap"
        summary = track(source, path, images=False, progress=False)
        log = log_summary(path)
    rss = source.rss_mib
    base, peak, last = rss[WARMUP], max(rss[WARMUP:]), rss[-1]
    growth = (peak - base) / base
    indices_ok = log["first_index"] == 0 and log["last_index"] == n - 1
    complete = log["frames"] == n and not log["truncated"] and not log["missing"] and indices_ok
    ok = growth < MAX_GROWTH and complete
    frame = summary.frame_ms
    return [Row("soak", "track --no-images", "silpose", f"demo {n} frames 640x480",
                median_ms=statistics.median(frame), min_ms=min(frame), max_ms=max(frame),
                repeats=len(frame),
                accuracy={"rss_start_mib": round(rss[0], 1), f"rss_at_{WARMUP}_mib": round(base, 1),
                          "rss_peak_after_mib": round(peak, 1), "rss_end_mib": round(last, 1),
                          "growth": round(growth, 4), "log_frames": log["frames"],
                          "log_complete": complete, "fps_run": round(summary.fps, 2)},
                note=f"{'PASS' if ok else 'FAIL'}: growth past frame {WARMUP} "
                     f"{100 * growth:.1f} % (limit {100 * MAX_GROWTH:.0f} %), log "
                     f"{'complete' if complete else 'INCOMPLETE'}; mean IoU {summary.mean_iou:.3f}")]
