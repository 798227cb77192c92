"""Exact nearest neighbours among 2-D points, on a uniform grid of buckets.

The explanation term pulls every silhouette pixel the model misses to its
nearest projected model node. :func:`nearest_points` answers those queries
exactly, in one kernel launch: the points are bucketed into square cells (a
counting sort), and one Taichi thread per query visits the cells in rings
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

__all__ = ["nearest_points"]


@ti.func
def _cell(x: ti.f64, y: ti.f64, grid: F64[1], dims: I32[1]):
    """(column, row) of the cell holding (x, y), clamped to the grid."""
    i = ti.min(ti.max(ti.cast(ti.floor((x - grid[0]) / grid[2]), ti.i32), 0), dims[0] - 1)
    j = ti.min(ti.max(ti.cast(ti.floor((y - grid[1]) / grid[2]), ti.i32), 0), dims[1] - 1)
    return i, j


@lean
@ti.kernel
def _nearest(points: F64[2], queries: F64[2], grid: F64[1], dims: I32[1], start: I32[1], cursor: I32[1],
             order: I32[1], index: I32[1], distance: F64[1]):
    """``grid`` = (x0, y0, cell), ``dims`` = (nx, ny). Bucket the points by cell (counts,
    a serial prefix sum, a scatter: cell c holds ``order[start[c]:start[c + 1]]``, in
    any order), then search each query's rings of cells."""
    nx, ny = dims[0], dims[1]
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for c in range(start.shape[0]):
        start[c] = 0
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for p in range(points.shape[0]):
        i, j = _cell(points[p, 0], points[p, 1], grid, dims)
        ti.atomic_add(start[j * nx + i + 1], 1)
    ti.loop_config(serialize=True)
    for c in range(nx * ny):
        start[c + 1] += start[c]
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for c in range(nx * ny):
        cursor[c] = start[c]
    ti.loop_config(serialize=runtime.SERIAL_SHORT_LOOPS)
    for p in range(points.shape[0]):
        i, j = _cell(points[p, 0], points[p, 1], grid, dims)
        order[ti.atomic_add(cursor[j * nx + i], 1)] = p
    for q in range(queries.shape[0]):
        qx, qy = queries[q, 0], queries[q, 1]
        ci, cj = _cell(qx, qy, grid, dims)
        best, best_d2 = -1, ti.f64(ti.math.inf)
        r = 0
        while r <= ti.max(nx, ny):
            for j in range(ti.max(cj - r, 0), ti.min(cj + r, ny - 1) + 1):
                edge_row = j == cj - r or j == cj + r
                i = ti.max(ci - r, 0)
                while i <= ti.min(ci + r, nx - 1):
                    c = j * nx + i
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
            reach = ti.cast(r, ti.f64) * grid[2]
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
    and queries must be finite.
    """
    P = real_array(points, "points", ("N", 2))
    Q = real_array(queries, "queries", ("M", 2))
    if len(P) == 0:
        raise ValueError("points is empty: there is nothing to be nearest to")
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    lo = np.array([P[:, 0].min(), P[:, 1].min()])
    extent = np.array([P[:, 0].max(), P[:, 1].max()]) - lo
    limit = 4 * len(P) + 1024          # cells at most about this many: far-flung points widen them
    cell = max(float(cell), float(np.sqrt(extent[0] * extent[1] / limit)), float(extent.max() / limit))
    dims = np.ceil(extent / cell).astype(np.int32) + 1
    cells = int(dims[0]) * int(dims[1])
    index, distance = np.empty(len(Q), np.int32), np.empty(len(Q))
    if len(Q):
        runtime.ensure()
        _nearest(P, Q, np.array([lo[0], lo[1], cell]), dims, np.empty(cells + 1, np.int32),
                 np.empty(cells, np.int32), np.empty(len(P), np.int32), index, distance)
    return index, distance
