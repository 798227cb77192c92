"""Gradient and Gauss-Newton Hessian sums over mesh nodes, reduced per block.

The silhouette terms of the paper (eqs. 4-8 for the area, eqs. 9-10 for the
attraction to the distance field) all end in sums over nodes ``i`` of the
node Jacobian ``J_i = dr_i/dx`` (2 x P) against a per-node vector and matrix:

    g = sum_i w_i J_i^T v_i,        H = sum_i w_i J_i^T M_i J_i.

For the attraction term ``v_i = dD/dr`` and ``M_i = d2D/dr2`` (or
``grad D grad D^T`` for a Gauss-Newton approximation) at ``r_i(x)``.
:func:`accumulate` is that sum as a blocked Taichi reduction;
:func:`gauss_newton`, the one-row-per-residual case, is a dense BLAS product.

For an articulated body the J_i need not be formed: a node p of a rigid part
has ``J_i = C_i [-[p]x  I] T`` with C_i the camera's 2 x 3 Jacobian and T the
part's twists, so a row ``b^T J_i`` is ``s^T T`` with the wrench
``s = (p x c, c)``, ``c = C_i^T b``. :func:`wrench_blocks` sums ``r s`` and
``s s^T`` per block of rows on one part (6 and 6 x 6 numbers), block by block
(in parallel on a GPU); the caller finishes with one small product per part.
"""

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F64, I32
from .checks import real_array
from .loops import serial

__all__ = ["BLOCKS", "accumulate", "gauss_newton", "wrench_blocks"]

BLOCKS = 64
"""Fixed number of point blocks: the summation order, hence the result, does not
depend on the number of threads."""

_V4 = ti.types.vector(4, ti.f64)


@lean
@ti.kernel
def _weigh(J: F64[3], v: F64[2],
           M: F64[3], w: F64[1],
           rows: ti.template(), copy: ti.i32,
           A: F64[2], U: F64[2]):
    """Row r = i rows + k (node i, row k): A = J_i, U = [w_i M_i J_i | w_i v_i | 0], padded.

    ``copy = 0`` when A is J itself (P a multiple of 4)."""
    params = J.shape[2]
    for i in range(J.shape[0]):
        wi = w[i]
        for k in ti.static(range(rows)):
            r = i * rows + k
            for q in range(params):
                s = ti.f64(0.0)
                for m in ti.static(range(rows)):
                    s += M[i, k, m] * J[i, m, q]
                U[r, q] = wi * s
            U[r, params] = wi * v[i, k]
            for q in range(params + 1, U.shape[1]):
                U[r, q] = 0.0
            if copy:
                for q in range(params):
                    A[r, q] = J[i, k, q]
                for q in range(params, A.shape[1]):
                    A[r, q] = 0.0


@lean
@ti.kernel
def _tiles(A: ti.types.ndarray(dtype=_V4, ndim=2), U: ti.types.ndarray(dtype=_V4, ndim=2),
           rows: ti.i32, symmetric: ti.i32, H: F64[3]):
    """Partial of block b, 4x4 tile (cp, cq) of [H | g]: parallel over (b, cp, cq),
    serial over the block's rows in order, 16 register accumulators."""
    n = A.shape[0] // rows
    for b, cp, cq in ti.ndrange(BLOCKS, A.shape[1], U.shape[1]):
        if symmetric == 0 or cq >= cp:
            acc = ti.Matrix.zero(ti.f64, 4, 4)
            for r in range((b * n // BLOCKS) * rows, ((b + 1) * n // BLOCKS) * rows):
                acc += A[r, cp].outer_product(U[r, cq])
            for k, m in ti.static(ti.ndrange(4, 4)):
                H[b, 4 * cp + k, 4 * cq + m] = acc[k, m]


_cache: dict = {}


def _buffers(nrows: int, ca: int, cu: int):
    """Work arrays for the last size seen, reused (calls are not thread-safe)."""
    key = (nrows, ca, cu)
    if _cache.get("key") != key:
        _cache.clear()
        _cache.update(key=key, bufs=(np.empty((nrows, ca, 4)), np.empty((nrows, cu, 4)),
                                     np.zeros((BLOCKS, 4 * ca, 4 * cu))))
    return _cache["bufs"]


def _reduce(J, v, M, w, names):
    """Blocked sums; ``names`` of (J, v, M, w) for the finiteness messages."""
    n, rows, params = J.shape
    if n == 0 or params == 0:
        return np.zeros(params), np.zeros((params, params))
    runtime.ensure()
    symmetric = rows == 1 or np.array_equal(M[:, 0, 1], M[:, 1, 0])
    ca, cu = (params + 3) // 4, (params + 4) // 4      # 4-wide chunks of A and of U (+ g column)
    A, U, Hb = _buffers(n * rows, ca, cu)
    copy = params % 4 != 0
    if not copy:
        A = J.reshape(n * rows, ca, 4)
    _weigh(J, v, M, w, rows, int(copy), A.reshape(n * rows, 4 * ca), U.reshape(n * rows, 4 * cu))
    _tiles(A, U, rows, int(symmetric), Hb)
    with np.errstate(invalid="ignore", over="ignore"):    # NaN input: raised below
        Hg = Hb.sum(0)
    g, H = Hg[:params, params].copy(), np.ascontiguousarray(Hg[:params, :params])
    if symmetric:
        H = np.triu(H) + np.triu(H, 1).T
    if not (np.isfinite(g).all() and np.isfinite(H).all()):
        # a NaN or infinity anywhere in the input reaches g or H (IEEE products and
        # sums never turn them finite), so the inputs are only scanned here
        for x, name in zip((J, v, M, w), names):
            if name and not np.isfinite(x).all():
                raise ValueError(f"{name} contains NaN or infinite values")
    return g, H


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
    A first Taichi kernel, parallel over nodes, lays out the rows ``J_i`` as a
    (2N, P) matrix A (J itself when P is a multiple of 4, else a zero-padded
    copy) and ``[w_i M_i J_i | w_i v_i]`` as U, so that ``[H | g] = A^T U``. The
    nodes are split into :data:`BLOCKS` contiguous blocks; a second kernel,
    parallel over (block, 4x4 tile of ``[H | g]``), sums the block's rows
    serially into 16 register accumulators (contiguous 4-wide loads); numpy adds
    the partials in block order. When every ``M_i`` is symmetric (checked
    exactly), only the tiles on and above the diagonal are formed and mirrored,
    halving the work. No atomics touch the P x P matrix, and the order of every
    addition is fixed, so repeated calls give bit-identical results on any
    thread count. Zero nodes give zeros. All arithmetic is float64.

    Inputs are scanned for NaN/infinity only when ``g`` or ``H`` comes out
    non-finite (IEEE sums and products never turn them finite), which saves a
    pass over J on the hot path. Work arrays are reused between calls of the
    same size, so calls are not thread-safe. A BLAS GEMM on the same A, U was
    measured no faster here (2 cores, shared) than the symmetric tile kernel.
    """
    J = real_array(J, "J", (None, 2, None), finite=False)
    n = len(J)
    v = real_array(v, "v", (n, 2), finite=False)
    M = real_array(M, "M", (n, 2, 2), finite=False)
    w = np.ones(n) if w is None else real_array(w, "w", (n,), finite=False)
    return _reduce(J, v, M, w, ("J", "v", "M", "w"))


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
    With one row per residual there is nothing to weigh per node, and ``H``
    is the dense product ``Jᵀ W J``: BLAS (through numpy; a symmetric rank-k
    update when unweighted) is the right tool for it, measured 5.8x faster
    than the blocked kernel of :func:`accumulate` at 3,400 rows x 32 on 2
    cores. Deterministic for a fixed BLAS thread count.
    """
    J = real_array(J, "J", (None, None), finite=False)
    n = len(J)
    r = real_array(r, "r", (n,), finite=False)
    Jw = J if w is None else J * real_array(w, "w", (n,), finite=False)[:, None]
    g, H = Jw.T @ r, Jw.T @ J
    if not (np.isfinite(g).all() and np.isfinite(H).all()):
        for x, name in ((J, "J"), (r, "r"), (w, "w")):
            if x is not None and not np.isfinite(x).all():
                raise ValueError(f"{name} contains NaN or infinite values")
    return g, H


@lean
@ti.kernel
def _wrench_blocks(points: F64[2], C: F64[3], node: I32[1], b: F64[2], r: F64[1], start: I32[1], out: F64[2],
                   serial: ti.template()):
    """Block g sums rows start[g] .. start[g+1]-1 serially, in order: out[g] = [Σ r s | Σ s sᵀ (6 × 6)]."""
    ti.loop_config(serialize=serial)
    for g in range(out.shape[0]):
        acc = ti.Vector.zero(ti.f64, 6)
        Q = ti.Matrix.zero(ti.f64, 6, 6)
        for m in range(start[g], start[g + 1]):
            n = node[m]
            c = ti.Vector([C[n, 0, j] * b[m, 0] + C[n, 1, j] * b[m, 1] for j in ti.static(range(3))])
            p = ti.Vector([points[n, 0], points[n, 1], points[n, 2]])
            s = ti.Vector([0.0] * 6, dt=ti.f64)
            pc = p.cross(c)
            for j in ti.static(range(3)):
                s[j], s[3 + j] = pc[j], c[j]
            acc += r[m] * s
            Q += s.outer_product(s)
        for j in ti.static(range(6)):
            out[g, j] = acc[j]
        for i in ti.static(range(6)):
            for j in ti.static(range(6)):
                out[g, 6 + 6 * i + j] = Q[i, j]


def wrench_blocks(points, C, nodes, b, r, block_start):
    """Per-block sums of the wrenches of rows ``b_m^T J_i(m)`` of an articulated body.

    Parameters
    ----------
    points : float (N, 3)
        World points p_i.
    C : float (N, 2, 3)
        Camera Jacobians dr_i/dp at them.
    nodes : int (M,)
        The point of each row, grouped into blocks of rows whose points move
        with one rigid part (a part, or a part for one set of rows): the rows
        of block g are ``block_start[g] .. block_start[g + 1] - 1``.
    b : float (M, 2)
        Image direction of each row.
    r : float (M,)
        Residual of each row.
    block_start : int (G + 1,)

    Returns
    -------
    w : float64 (G, 6)
        ``sum r_m s_m`` per block, with ``s = (p x c, c)`` and ``c = C^T b``.
    Q : float64 (G, 6, 6)
        ``sum s_m s_m^T`` per block.

    Notes
    -----
    With T_g (6 x K) the twists of block g's part, ``g = sum_g T_g^T w_g`` and
    ``H = sum_g T_g^T Q_g T_g`` are the Gauss-Newton gradient and Hessian of
    ``1/2 sum r_m^2`` for rows ``A_m = s_m^T T_g``. Each block's rows are
    summed in order by one thread: the result does not depend on the thread count.
    """
    X = real_array(points, "points", ("N", 3), finite=False)
    C = real_array(C, "C", (len(X), 2, 3), finite=False)
    node = np.ascontiguousarray(nodes, dtype=np.int32)
    m = node.shape[0]
    b = real_array(b, "b", (m, 2), finite=False)
    r = real_array(r, "r", (m,), finite=False)
    start = np.ascontiguousarray(block_start, dtype=np.int32)
    if start.ndim != 1 or start.size < 1 or start[0] != 0 or start[-1] != m or np.any(np.diff(start) < 0):
        raise ValueError(f"block_start must rise from 0 to the {m} rows")
    if m and (node.min() < 0 or node.max() >= len(X)):
        raise ValueError(f"nodes index points outside [0, {len(X)})")
    out = np.zeros((start.size - 1, 42))
    if m:
        runtime.ensure()
        _wrench_blocks(X, C, node, b, r, start, out, serial(m))
    return out[:, :6], out[:, 6:].reshape(-1, 6, 6)
