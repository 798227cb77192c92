"""Exact nearest neighbours among 2-D points, on a uniform grid of buckets.

The explanation term pulls every silhouette pixel the model misses to its
nearest projected model node. :func:`nearest_points` answers those queries
exactly, in one kernel launch (:func:`nearest_points_batch`: several sets of
points and queries, a batch's members, in one): the points are bucketed into
square cells (a counting sort), and one Taichi thread per query visits the cells in rings
of growing Chebyshev distance around its own, stopping once no farther ring
can hold a nearer point. Queries near the points, as the explanation's are,
finish after a ring or two.
"""

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F64, I32
from .checks import real_array

__all__ = ["nearest_points", "nearest_points_batch"]


@ti.func
def _cell(x: ti.f64, y: ti.f64, grid: F64[2], dims: I32[2], b: ti.i32):
    """(column, row) of the cell of set b holding (x, y), clamped to its grid."""
    i = ti.min(ti.max(ti.cast(ti.floor((x - grid[b, 0]) / grid[b, 2]), ti.i32), 0), dims[b, 0] - 1)
    j = ti.min(ti.max(ti.cast(ti.floor((y - grid[b, 1]) / grid[b, 2]), ti.i32), 0), dims[b, 1] - 1)
    return i, j


@lean
@ti.kernel
def _nearest(points: F64[2], point_set: I32[1], queries: F64[2], query_set: I32[1], grid: F64[2], dims: I32[2],
             first_cell: I32[1], start: I32[1], cursor: I32[1], order: I32[1], index: I32[1], distance: F64[1]):
    """Set b's grid is ``grid[b]`` = (x0, y0, cell), ``dims[b]`` = (nx, ny), its cells from
    ``first_cell[b]``. Bucket the points by cell (counts, a serial prefix sum, a scatter: cell c
    holds ``order[start[c]:start[c + 1]]``, in any order), then search each query's rings of
    cells in its own set's grid."""
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for c in range(start.shape[0]):
        start[c] = 0
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for p in range(points.shape[0]):
        b = point_set[p]
        i, j = _cell(points[p, 0], points[p, 1], grid, dims, b)
        ti.atomic_add(start[first_cell[b] + j * dims[b, 0] + i + 1], 1)
    ti.loop_config(serialize=True)
    for c in range(cursor.shape[0]):
        start[c + 1] += start[c]
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for c in range(cursor.shape[0]):
        cursor[c] = start[c]
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for p in range(points.shape[0]):
        b = point_set[p]
        i, j = _cell(points[p, 0], points[p, 1], grid, dims, b)
        order[ti.atomic_add(cursor[first_cell[b] + j * dims[b, 0] + i], 1)] = p
    for q in range(queries.shape[0]):
        b = query_set[q]
        nx, ny, c0 = dims[b, 0], dims[b, 1], first_cell[b]
        qx, qy = queries[q, 0], queries[q, 1]
        ci, cj = _cell(qx, qy, grid, dims, b)
        best, best_d2 = -1, ti.f64(ti.math.inf)
        r = 0
        while r <= ti.max(nx, ny):
            for j in range(ti.max(cj - r, 0), ti.min(cj + r, ny - 1) + 1):
                edge_row = j == cj - r or j == cj + r
                i = ti.max(ci - r, 0)
                while i <= ti.min(ci + r, nx - 1):
                    c = c0 + j * nx + i
                    for k in range(start[c], start[c + 1]):
                        p = order[k]
                        dx, dy = points[p, 0] - qx, points[p, 1] - qy
                        d2 = dx * dx + dy * dy
                        if d2 < best_d2 or (d2 == best_d2 and p < best):
                            best, best_d2 = p, d2
                    # inside the ring only its first and last columns are on it
                    if edge_row or i == ci + r:
                        i += 1
                    else:
                        i = ci + r
            # every point of ring r + 1 or beyond is at least r cells away
            reach = ti.cast(r, ti.f64) * grid[b, 2]
            if best >= 0 and best_d2 <= reach * reach:
                break
            r += 1
        index[q] = best
        distance[q] = ti.sqrt(best_d2)


def nearest_points(points, queries, *, cell: float = 4.0):
    """The nearest of ``points`` to each query, exactly.

    Parameters
    ----------
    points : float (N, 2)
        E.g. the model's projected nodes (pixels). At least one.
    queries : float (M, 2)
        E.g. silhouette pixels.
    cell : float
        Side of the grid's cells, in the points' units; widened when the
        points spread so far that the grid would need more than about
        4 N + 1024 cells (a point projected from near the camera, say).

    Returns
    -------
    index : int32 (M,)
        The nearest point's row; among equidistant points, the lowest.
    distance : float64 (M,)

    Notes
    -----
    The cells cover the points' bounding box; a query outside it starts
    from the nearest cell. After the ring of cells at Chebyshev distance r
    around the query's cell, every unvisited point is at least ``r cell``
    away, so the search stops once the best distance is within that. Points
    and queries must be finite. :func:`nearest_points_batch` answers several
    such sets in one launch.

    Examples
    --------
    >>> index, distance = nearest_points([[0, 0], [3, 0]], [[1, 0], [2.5, 1]])
    >>> index.tolist(), distance.round(3).tolist()
    ([0, 1], [1.0, 1.118])
    """
    return nearest_points_batch([points], [queries], cell=cell)[0]


def nearest_points_batch(points, queries, *, cell: float = 4.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`nearest_points` of B sets at once, one launch: ``points[b]`` against ``queries[b]``.

    Each set has its own grid (its points' box), and its answers index its own
    points: the same as B calls of :func:`nearest_points`.

    Examples
    --------
    >>> [i.tolist() for i, _ in nearest_points_batch([[[0, 0], [3, 0]], [[5, 5]]], [[[2, 0]], [[0, 0], [9, 9]]])]
    [[1], [0, 0]]
    """
    if len(points) != len(queries):
        raise ValueError(f"got {len(points)} point sets but {len(queries)} query sets")
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    P = [real_array(p, "points", ("N", 2)) for p in points]
    Q = [real_array(q, "queries", ("M", 2)) for q in queries]
    if any(len(p) == 0 for p in P):
        raise ValueError("points is empty: there is nothing to be nearest to")
    grid, dims = np.empty((len(P), 3)), np.empty((len(P), 2), np.int32)
    for b, p in enumerate(P):
        lo = np.array([p[:, 0].min(), p[:, 1].min()])
        extent = np.array([p[:, 0].max(), p[:, 1].max()]) - lo
        limit = 4 * len(p) + 1024          # cells at most about this many: far-flung points widen them
        side = max(float(cell), float(np.sqrt(extent[0] * extent[1] / limit)), float(extent.max() / limit))
        grid[b], dims[b] = (lo[0], lo[1], side), np.ceil(extent / side).astype(np.int32) + 1
    first_cell = np.concatenate([[0], np.cumsum(dims[:, 0].astype(np.int64) * dims[:, 1])]).astype(np.int32)
    n_points, n_queries = np.array([len(p) for p in P]), np.array([len(q) for q in Q])
    index, distance = np.empty(n_queries.sum(), np.int32), np.empty(n_queries.sum())
    if len(index):
        runtime.ensure()
        sets = np.arange(len(P), dtype=np.int32)
        _nearest(np.concatenate(P), np.repeat(sets, n_points), np.concatenate(Q), np.repeat(sets, n_queries),
                 grid, dims, first_cell, np.empty(first_cell[-1] + 1, np.int32), np.empty(first_cell[-1], np.int32),
                 np.empty(n_points.sum(), np.int32), index, distance)
    index -= np.repeat(np.concatenate([[0], np.cumsum(n_points)[:-1]]), n_queries).astype(np.int32)
    cut = np.cumsum(n_queries)[:-1]
    return list(zip(np.split(index, cut), np.split(distance, cut)))
