"""Annotations of the ndarray arguments the kernels share: ``F64[2]`` is a 2-D float64 array."""

import taichi as ti

__all__ = ["F32", "F64", "I32", "I64", "U8"]


def _by_ndim(dtype) -> dict:
    return {ndim: ti.types.ndarray(dtype=dtype, ndim=ndim) for ndim in (1, 2, 3)}


F32, F64, I32, I64, U8 = (_by_ndim(t) for t in (ti.f32, ti.f64, ti.i32, ti.i64, ti.u8))
