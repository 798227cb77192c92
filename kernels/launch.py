"""Lean kernel launches: Taichi's compiled kernel called with numpy arguments set directly.

A launcher on Taichi's internals, kept apart from :mod:`runtime` (which only
initialises Taichi) so that the one place that depends on those internals is
plain to see; it falls back to Taichi's own call wherever they differ.
"""

from __future__ import annotations

import numpy as np
import taichi as ti

__all__ = ["lean"]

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
