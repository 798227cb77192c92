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
"""

from __future__ import annotations

import contextlib
import io
import os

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


def init(arch: str | None = None, threads: int | None = None, *, debug: bool = False,
         blas_threads: int | None = 1) -> str:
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


# ----------------------------------------------------------------------------- lean launches
def lean(kernel):
    """``kernel`` (a ``@ti.kernel``) with a lean launch path for numpy arguments.

    Taichi's own call processes every argument in Python: measured on the
    CPU here, about 250 µs to launch a kernel with 7 arrays and 2 scalars,
    against 0.1–1 ms of work in our kernels. The first call with a new
    argument signature (dtype and dimensions of each array, the values of the
    template arguments) goes through Taichi, which checks the arguments and
    compiles; later calls with the same signature launch that compiled
    kernel with their arguments set directly, as Taichi's call sets them
    (C-contiguous arrays by pointer and shape, scalars by value): 100 µs for
    the same launch. An argument of any other kind (a non-contiguous array,
    a Taichi ndarray) takes Taichi's path, as does a kernel with a return
    value; with a Taichi whose internals differ (no ``compiled_kernels``, or
    launch calls that fail with AttributeError or TypeError) every call does.
    """
    primal = getattr(kernel, "_primal", None)
    if primal is None or not hasattr(primal, "compiled_kernels") or primal.return_type is not None:
        return kernel
    from taichi.lang import impl
    from taichi.types import primitive_types

    kinds, element_dims = [], []   # per argument: "template", "float", "int", "uint" or "array"
    for arg in primal.arguments:
        a = arg.annotation
        dtype = getattr(a, "dtype", None)
        element_dims.append(0 if dtype is None or id(dtype) in primitive_types.type_ids else dtype.ndim)
        if isinstance(a, ti.template):
            kinds.append("template")
        elif id(a) in primitive_types.real_type_ids:
            kinds.append("float")
        elif id(a) in primitive_types.integer_type_ids:
            kinds.append("uint" if a in (ti.u8, ti.u16, ti.u32, ti.u64) else "int")
        else:
            kinds.append("array")
    # (argument position, launch-context index, kind): templates are compiled in, not passed
    passed = [i for i, kind in enumerate(kinds) if kind != "template"]
    slots = [(i, (n,), kinds[i]) for n, i in enumerate(passed)]
    compiled: dict = {}  # signature → (Taichi runtime, its compiled kernel)

    def signature(args):
        """What picks the compiled kernel; None where an argument needs Taichi's own handling."""
        key = []
        for a, kind in zip(args, kinds):
            if kind == "template":
                key.append(a)
            elif kind == "array":
                key.append((a.dtype.num, a.ndim) if isinstance(a, np.ndarray) and a.flags.c_contiguous else None)
            else:
                key.append("#" if isinstance(a, (int, float, np.number)) else None)
        return tuple(key)

    usable = [True]      # False once these internals turn out to differ (another Taichi)

    def launch(*args):
        runtime = impl.get_runtime()          # a new one after ti.reset / ti.init
        key = signature(args) if usable[0] and len(args) == len(kinds) else None
        entry = compiled.get(key)
        if entry is None or entry[0] is not runtime:
            kernel(*args)
            if key is not None and not any(k is None for k in key):
                compiled[key] = (runtime, primal.compiled_kernels[primal.ensure_compiled(*args)])
            return
        try:
            _set_and_launch(runtime.prog, entry[1], args)
        except (AttributeError, TypeError):   # Taichi's own path from now on
            usable[0] = False
            kernel(*args)

    def _set_and_launch(prog, entry, args):
        ctx = entry.make_launch_context()
        for i, index, kind in slots:
            a = args[i]
            if kind == "array":     # the shape without the element's (a vector dtype's) dimensions
                shape = a.shape[:a.ndim - element_dims[i]] if element_dims[i] else a.shape
                ctx.set_arg_external_array_with_shape(index, a.ctypes.data, a.nbytes, shape, 0)
            elif kind == "float":
                ctx.set_arg_float(index, float(a))
            elif kind == "int":
                ctx.set_arg_int(index, int(a))
            else:
                ctx.set_arg_uint(index, int(a))
        prog.launch_kernel(prog.compile_kernel(prog.config(), prog.get_device_caps(), entry), ctx)

    launch.__wrapped__ = kernel
    launch.__doc__ = kernel.__doc__
    return launch
