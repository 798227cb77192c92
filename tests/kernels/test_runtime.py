import os
import platform
import sys

import numpy as np
import pytest
import taichi as ti
import threadpoolctl

from silpose.kernels import runtime


def test_one_initialisation_owns_the_threads():
    arch = runtime.init()                      # already initialised by conftest: a no-op
    assert arch == runtime.arch() and runtime.threads() >= 1
    assert runtime.SERIAL_SHORT_LOOPS == (arch in ("x64", "arm64"))   # short loops serial on the CPU only
    # numpy's BLAS, the one silpose's matrix products run on (libraries loaded later keep theirs)
    blas = [p for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas" and "numpy" in p["filepath"]]
    assert blas and all(p["num_threads"] == 1 for p in blas)


def test_bad_arch_requests():
    with pytest.raises(ValueError, match="unknown Taichi arch"):
        runtime.init("tpu")
    other = "cuda" if runtime.arch() != "cuda" else "vulkan"
    with pytest.raises(RuntimeError, match="already initialised"):
        runtime.init(other)


def _resident_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.skipif(not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
                    reason="the heap is kept with glibc's mallopt")
def test_freed_memory_stays_for_the_next_evaluation():
    runtime.ensure()
    assert runtime._state["heap_kept"]
    block = np.ones(48 * 2**20 // 8)            # 48 MiB, past glibc's default mmap threshold (32 MiB at most)
    before = _resident_mb()
    del block
    assert before - _resident_mb() < 8         # not handed back: the next batch reuses it without page faults
