"""The one place that initialises Taichi.

Every kernel wrapper calls :func:`ensure` before its first launch, so user code
never has to touch ``ti.init``. The architecture comes from :func:`init`'s
``arch`` argument, else the ``SILPOSE_ARCH`` environment variable (``cpu``,
``cuda``, ``vulkan``, ``metal``, ``gpu``), else the CPU. ``SILPOSE_THREADS``
sets the CPU thread count. The offline cache is on, so kernels compile once per
machine, not once per process.

The CPU's threads are Taichi's: :func:`init` also limits BLAS (numpy's
matrix products) to one thread, process-wide. silpose's products are small
(Gauss–Newton sums of a few thousand rows × 34), and BLAS's own thread pool
spinning against Taichi's on the same cores made one such product take
0.5–49 ms instead of 0.21 ms single-threaded (2 cores, loaded).
``blas_threads=None`` leaves BLAS alone.

It also keeps freed memory for reuse (glibc's allocator, process-wide): an
evaluation of 64 hypotheses allocates and frees temporaries of up to 94 MB at once,
which glibc by default hands back to the system and faults in again page by
page: such a batch took 156–206 ms, against 119–133 ms with the memory kept
(medians of 15 batches, two runs each, 2 cores).
``keep_heap=False`` leaves the allocator alone.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # keep our CLI's stdout clean

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402
import threadpoolctl  # noqa: E402

_ARCHES = {
    "cpu": ti.cpu,
    "cuda": ti.cuda,
    "vulkan": ti.vulkan,
    "metal": ti.metal,
    "gpu": ti.gpu,
}

_state: dict = {}

#: Whether the kernels run their short loops (a few thousand cheap iterations:
#: visibility, sampling, projection, the per-part sums) on one thread. :func:`init`
#: sets it, True on the CPU, before any kernel compiles. There a parallel loop
#: costs its thread-pool dispatch (about 35 µs on 2 cores) and, this short, gains
#: nothing from a second core: serial, a fit frame took 45–47 ms instead of 48–51
#: (three runs each). On a GPU they stay parallel.
SERIAL_SHORT_LOOPS = True


#: glibc's ``mallopt`` parameters and what :func:`init` sets them to: memory of up to
#: 1 GiB comes from the heap and freed memory stays there (the defaults: 128 KiB, rising,
#: and anything past 128 KiB free at the heap's top is given back).
_HEAP = {-1: 1 << 30, -3: 1 << 30}    # M_TRIM_THRESHOLD, M_MMAP_THRESHOLD


def _keep_heap() -> bool:
    """Set :data:`_HEAP` where the C library is glibc; True if it was."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return all(mallopt(key, value) == 1 for key, value in _HEAP.items())


def init(arch: str | None = None, threads: int | None = None, *, debug: bool = False,
         blas_threads: int | None = 1, keep_heap: bool = True) -> str:
    """Initialise Taichi once and return the name of the architecture in use.

    Calling it again with the same settings is a no-op; asking for a different
    architecture after initialisation raises ``RuntimeError`` (Taichi cannot
    switch without discarding every field and compiled kernel).
    """
    name = (arch or os.environ.get("SILPOSE_ARCH") or "cpu").lower()
    if name not in _ARCHES:
        raise ValueError(f"unknown Taichi arch {name!r}; choose one of {sorted(_ARCHES)}")
    if _state:
        if arch is not None and name != _state["requested"]:
            raise RuntimeError(
                f"Taichi already initialised on {_state['arch']}; cannot switch to {name}"
            )
        return _state["arch"]
    if threads is None and os.environ.get("SILPOSE_THREADS"):
        threads = int(os.environ["SILPOSE_THREADS"])
    kwargs = dict(arch=_ARCHES[name], offline_cache=True, log_level=ti.WARN, debug=debug,
                  default_fp=ti.f32, default_ip=ti.i32)
    if threads:
        kwargs["cpu_max_num_threads"] = int(threads)
    with contextlib.redirect_stdout(io.StringIO()):  # ti.init prints "Starting on arch=..."
        ti.init(**kwargs)
    if blas_threads is not None:
        threadpoolctl.threadpool_limits(blas_threads, user_api="blas")
    _state.update(heap_kept=keep_heap and _keep_heap())
    _state.update(requested=name, arch=str(ti.lang.impl.current_cfg().arch).split(".")[-1],
                  threads=threads or os.cpu_count())
    global SERIAL_SHORT_LOOPS
    SERIAL_SHORT_LOOPS = _state["arch"] in ("x64", "arm64")
    return _state["arch"]


def ensure() -> None:
    """Initialise with the defaults if nobody has yet."""
    if not _state:
        init()


def arch() -> str:
    """Name of the architecture Taichi runs on (initialising if needed)."""
    ensure()
    return _state["arch"]


def threads() -> int:
    """CPU threads Taichi may use."""
    ensure()
    return int(_state["threads"])
