from unittest import mock

import numpy as np
import pytest
import taichi as ti

from silpose.kernels import runtime
from silpose.kernels.launch import lean
from silpose.kernels.arrays import F64, I32


_V2 = ti.types.vector(2, ti.f64)


def _axpy_kernel():
    """A fresh lean kernel of every argument kind: arrays (one of vectors), scalars, a template."""
    @lean
    @ti.kernel
    def axpy(out: F64[1], x: F64[2], v: ti.types.ndarray(dtype=_V2, ndim=1), idx: I32[1],
             a: ti.f64, k: ti.i32, twice: ti.template()):
        for n in range(out.shape[0]):
            s = a * x[n, 1] + v[n][0] + k * idx[n]
            if ti.static(twice):
                s *= 2.0
            out[n] += s

    return axpy


_axpy = _axpy_kernel()


def _reference(x, v, idx, a, k, twice):
    return (a * x[:, 1] + v[:, 0] + k * idx) * (2.0 if twice else 1.0)


def test_lean_launches_match_taichis_own():
    rng = np.random.default_rng(0)
    x, v, idx = rng.normal(size=(7, 3)), rng.normal(size=(7, 2)), rng.integers(0, 9, 7).astype(np.int32)
    for twice in (False, True, False):         # the first call of each signature compiles, the next are lean
        for a, k in ((0.5, 2), (-1.5, 3)):
            out = np.zeros(7)
            _axpy(out, x, v, idx, a, k, twice)
            np.testing.assert_allclose(out, _reference(x, v, idx, a, k, twice), rtol=1e-15)
    primal = _axpy.__wrapped__._primal
    with mock.patch.object(type(primal), "__call__", side_effect=AssertionError("took Taichi's path")):
        out = np.zeros(7)
        _axpy(out, x, v, idx, 2.0, 1, True)   # a signature seen before: launched lean
        np.testing.assert_allclose(out, _reference(x, v, idx, 2.0, 1, True), rtol=1e-15)
    out = np.zeros(14)[::2]                    # not contiguous: Taichi's own path and its error
    with pytest.raises(ValueError, match="contiguous"):
        _axpy(out, x, v, idx, 0.5, 2, False)
    with pytest.raises(Exception, match="(?i)dtype|type"):
        _axpy(np.zeros(7, np.float32), x, v, idx, 0.5, 2, False)


def test_lean_falls_back_when_the_internals_differ():
    rng = np.random.default_rng(1)
    x, v, idx = rng.normal(size=(5, 3)), rng.normal(size=(5, 2)), rng.integers(0, 9, 5).astype(np.int32)

    axpy = _axpy_kernel()                                     # its own: the fallback is per kernel
    out = np.zeros(5)
    axpy(out, x, v, idx, 1.0, 1, False)                      # compiles, through Taichi
    primal = axpy.__wrapped__._primal
    kernel_cls = type(next(iter(primal.compiled_kernels.values())))
    original, calls = kernel_cls.make_launch_context, []

    def first_fails(self):          # the lean launch's call fails, Taichi's own then works
        calls.append(1)
        if len(calls) == 1:
            raise AttributeError("another Taichi")
        return original(self)

    with mock.patch.object(kernel_cls, "make_launch_context", first_fails):
        axpy(out, x, v, idx, 1.0, 1, False)
        axpy(out, x, v, idx, 1.0, 1, False)                  # no longer lean: Taichi's path
    assert len(calls) == 3
    np.testing.assert_allclose(out, 3 * _reference(x, v, idx, 1.0, 1, False), rtol=1e-15)
