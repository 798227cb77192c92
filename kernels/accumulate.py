"""Gradient and Gauss-Newton Hessian sums over mesh nodes, reduced per block.

The silhouette terms of the paper (eqs. 4-8 for the area, eqs. 9-10 for the
attraction to the distance field) all end in sums over nodes ``i`` of the
node Jacobian ``J_i = dr_i/dx`` (2 x P) against a per-node vector and matrix:

    g = sum_i w_i J_i^T v_i,        H = sum_i w_i J_i^T M_i J_i.

For the attraction term ``v_i = dD/dr`` and ``M_i = d2D/dr2`` (or
``grad D grad D^T`` for a Gauss-Newton approximation) at ``r_i(x)``.
"""

import numpy as np
import taichi as ti

from . import runtime

__all__ = ["BLOCKS", "accumulate", "gauss_newton"]

BLOCKS = 64
"""Fixed number of point blocks: the summation order, hence the result, does not
depend on the number of threads."""


@ti.kernel
def _weigh(J: ti.types.ndarray(dtype=ti.f64, ndim=3), v: ti.types.ndarray(dtype=ti.f64, ndim=2),
           M: ti.types.ndarray(dtype=ti.f64, ndim=3), w: ti.types.ndarray(dtype=ti.f64, ndim=1),
           A: ti.types.ndarray(dtype=ti.f64, ndim=2), U: ti.types.ndarray(dtype=ti.f64, ndim=2),
           wv: ti.types.ndarray(dtype=ti.f64, ndim=1)):
    """Column r = i K + k (node i, row k): A = J^T, U = (w M J)^T, wv = w v."""
    rows, params = J.shape[1], J.shape[2]
    for i, k in ti.ndrange(J.shape[0], rows):
        r = i * rows + k
        wv[r] = w[i] * v[i, k]
        for q in range(params):
            s = ti.f64(0.0)
            for m in range(rows):
                s += M[i, k, m] * J[i, m, q]
            A[q, r] = J[i, k, q]
            U[q, r] = w[i] * s


@ti.kernel
def _blocks(A: ti.types.ndarray(dtype=ti.f64, ndim=2), U: ti.types.ndarray(dtype=ti.f64, ndim=2),
            wv: ti.types.ndarray(dtype=ti.f64, ndim=1), rows: ti.i32,
            g: ti.types.ndarray(dtype=ti.f64, ndim=2), H: ti.types.ndarray(dtype=ti.f64, ndim=3)):
    """Partials of block b, row p: parallel over (b, p), serial over the block's columns."""
    params, n = A.shape[0], A.shape[1] // rows
    for b, p in ti.ndrange(BLOCKS, params):
        r0, r1 = (b * n // BLOCKS) * rows, ((b + 1) * n // BLOCKS) * rows
        s = ti.f64(0.0)
        for r in range(r0, r1):
            s += A[p, r] * wv[r]
        g[b, p] = s
        for q in range(params):
            h = ti.f64(0.0)
            for r in range(r0, r1):
                h += A[p, r] * U[q, r]
            H[b, p, q] = h


def _array(x, name: str, shape: tuple) -> np.ndarray:
    """``x`` as contiguous float64 of ``shape`` (None = any), finite, or ValueError."""
    x = np.asarray(x)
    if x.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise ValueError(f"{name} must be real numbers, got dtype {x.dtype}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(x, np.float64)


def _reduce(J, v, M, w):
    n, rows, params = J.shape
    if n == 0 or params == 0:
        return np.zeros(params), np.zeros((params, params))
    runtime.ensure()
    A, U = np.empty((params, n * rows)), np.empty((params, n * rows))
    wv = np.empty(n * rows)
    g, H = np.empty((BLOCKS, params)), np.empty((BLOCKS, params, params))
    _weigh(J, v, M, w, A, U, wv)
    _blocks(A, U, wv, rows, g, H)
    return g.sum(0), H.sum(0)


def accumulate(J, v, M, w=None):
    """Sum per-node gradient and Hessian contributions.

    Parameters
    ----------
    J : float (N, 2, P)
        Jacobian of each projected node ``r_i`` w.r.t. the P parameters.
    v : float (N, 2)
        Per-node vector, e.g. ``dD/dr`` at ``r_i`` (eq. 10).
    M : float (N, 2, 2)
        Per-node matrix, e.g. ``d2D/dr2`` at ``r_i``.
    w : float (N,), optional
        Per-node weights (default 1), e.g. visibility times ``1/sigma^2`` (eq. 9).

    Returns
    -------
    g : float64 (P,)
        ``sum_i w_i J_i^T v_i``.
    H : float64 (P, P)
        ``sum_i w_i J_i^T M_i J_i``.

    Notes
    -----
    A first kernel, parallel over nodes, lays out ``J_i^T`` and
    ``(w_i M_i J_i)^T`` as the columns of two (P, 2N) matrices. The nodes are
    split into :data:`BLOCKS` contiguous blocks; a second kernel, parallel over
    (block, parameter p), sums the block's columns serially (contiguous rows,
    register accumulators) into the partials ``g_b[p]`` and ``H_b[p, :]``; numpy
    adds the partials in block order. No atomics touch the P x P matrix, and the order
    of every addition is fixed, so repeated calls give bit-identical results on
    any thread count. Zero nodes give
    zeros. All arithmetic is float64.
    """
    J = _array(J, "J", (None, 2, None))
    n = len(J)
    v = _array(v, "v", (n, 2))
    M = _array(M, "M", (n, 2, 2))
    w = np.ones(n) if w is None else _array(w, "w", (n,))
    return _reduce(J, v, M, w)


def gauss_newton(J, r, w=None):
    """Gradient and Gauss-Newton Hessian of ``1/2 sum_i w_i r_i^2``.

    Parameters
    ----------
    J : float (N, P)
        Gradient of each scalar residual ``r_i`` w.r.t. the parameters, e.g.
        ``dD/dr J_i`` for ``e_si = D(r_i(x))`` (eq. 10).
    r : float (N,)
        Residuals.
    w : float (N,), optional
        Weights (default 1).

    Returns
    -------
    g : float64 (P,)
        ``sum_i w_i r_i J_i``.
    H : float64 (P, P)
        ``sum_i w_i J_i^T J_i``.

    Notes
    -----
    The same blocked, deterministic reduction as :func:`accumulate`, with one
    row per node and ``M_i = 1``.
    """
    J = _array(J, "J", (None, None))
    n = len(J)
    r = _array(r, "r", (n,))
    w = np.ones(n) if w is None else _array(w, "w", (n,))
    return _reduce(J[:, None, :], r[:, None], np.ones((n, 1, 1)), w)
