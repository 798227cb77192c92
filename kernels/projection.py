"""Pinhole projection of many points, and the image Jacobians of articulated points.

Conventions as OpenCV: camera frame x right, y down, z forward; world point X
maps to ``c = R X + t`` and to the pixel ``(fx c_x/c_z + cx, fy c_y/c_z + cy)``.

A point p of an articulated chain moved by a twist (ω, v0), i.e. with
velocity ω × p + v0, has the image derivative C (ω × p + v0) with
C = ∂r/∂p the 2×3 projection Jacobian (paper eq. 12–13 need these J_i).
:func:`project_articulated` evaluates r_i and J_i for every point and every
twist whose subtree holds the point, in one kernel parallel over points.
"""

import numpy as np
import taichi as ti

from . import runtime

_f64_1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_f64_2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
_f64_3 = ti.types.ndarray(dtype=ti.f64, ndim=3)
_i32_1 = ti.types.ndarray(dtype=ti.i32, ndim=1)
_i32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)


@ti.func
def _pinhole(X: _f64_2, n: ti.i32, cam: _f64_1, xy: _f64_2, depth: _f64_1):
    """Project point n into xy/depth; return its 2×3 Jacobian (zero at or behind ``near``).

    ``cam`` packs R (row-major, 9), t (3), fx, fy, cx, cy and near (17 values):
    one kernel argument instead of five (each costs launch time)."""
    c = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
    for i in ti.static(range(3)):
        c[i] = cam[3 * i] * X[n, 0] + cam[3 * i + 1] * X[n, 1] + cam[3 * i + 2] * X[n, 2] + cam[9 + i]
    depth[n] = c[2]
    C = ti.Matrix.zero(ti.f64, 2, 3)
    if c[2] != 0.0:
        iz = 1.0 / c[2]
        u, v = c[0] * iz, c[1] * iz
        xy[n, 0] = cam[12] * u + cam[14]
        xy[n, 1] = cam[13] * v + cam[15]
        if c[2] > cam[16]:
            for j in ti.static(range(3)):
                C[0, j] = cam[12] * iz * (cam[j] - u * cam[6 + j])
                C[1, j] = cam[13] * iz * (cam[3 + j] - v * cam[6 + j])
    else:
        xy[n, 0] = ti.math.nan
        xy[n, 1] = ti.math.nan
    return C


@ti.kernel
def _project(X: _f64_2, cam: _f64_1, want_jacobian: ti.i32, xy: _f64_2, depth: _f64_1, J: _f64_3):
    for n in range(X.shape[0]):
        C = _pinhole(X, n, cam, xy, depth)
        if want_jacobian != 0:
            for r, j in ti.static(ti.ndrange(2, 3)):
                J[n, r, j] = C[r, j]


@ti.kernel
def _project_articulated(X: _f64_2, cam: _f64_1, point_group: _i32_1, twists: _f64_2,
                         active: _i32_2, columns: _i32_1, xy: _f64_2, depth: _f64_1, J: _f64_3):
    """``active[g]``: how many twists move group g, then their indices; ``columns``: each
    twist's output column. Only a point's own twists are visited."""
    for n in range(X.shape[0]):
        C = _pinhole(X, n, cam, xy, depth)
        px, py, pz = X[n, 0], X[n, 1], X[n, 2]
        g = point_group[n]
        for j in range(active[g, 0]):
            k = active[g, j + 1]
            wx, wy, wz = twists[0, k], twists[1, k], twists[2, k]
            vx = wy * pz - wz * py + twists[3, k]
            vy = wz * px - wx * pz + twists[4, k]
            vz = wx * py - wy * px + twists[5, k]
            col = columns[k]
            for r in ti.static(range(2)):
                J[n, r, col] += C[r, 0] * vx + C[r, 1] * vy + C[r, 2] * vz


def _active(moves, twist_group) -> np.ndarray:
    """(G, 1 + T) int32: per group, the number of twists that move it, then their indices."""
    moving = np.asarray(moves)[:, np.asarray(twist_group)] != 0          # (G, T)
    table = np.zeros((moving.shape[0], 1 + moving.shape[1]), np.int32)
    table[:, 0] = moving.sum(1)
    order = np.argsort(~moving, axis=1, kind="stable")                   # moving twists first
    table[:, 1:] = order
    return table


def _points(points) -> np.ndarray:
    X = np.ascontiguousarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {X.shape}")
    return X


def _camera(fx, fy, cx, cy, R, t, near) -> np.ndarray:
    return np.concatenate([np.asarray(R, np.float64).ravel(), np.asarray(t, np.float64).ravel(),
                           [fx, fy, cx, cy, near]])


def pinhole_project(points, fx, fy, cx, cy, R, t, *, near=1e-3, jacobian=False):
    """Image points (N, 2), camera depths (N,) and, if asked, ∂xy/∂X (N, 2, 3) of world points.

    Points behind the camera keep their pinhole projection ``(K X)[:2] / z``
    (what near-plane clipping in the rasterizer needs); ``xy`` is NaN only
    where ``z == 0``. Jacobian rows are 0 for points at or behind ``near``.
    """
    X = _points(points)
    n = X.shape[0]
    xy, depth = np.empty((n, 2)), np.empty(n)
    J = np.zeros((n, 2, 3) if jacobian else (1, 2, 3))
    if n:
        runtime.ensure()
        _project(X, _camera(fx, fy, cx, cy, R, t, near), int(jacobian), xy, depth, J)
    return xy, depth, (J if jacobian else None)


def project_articulated(points, fx, fy, cx, cy, R, t, *, point_group, twists, twist_group, moves,
                        twist_column=None, n_columns=None, near=1e-3):
    """Pinhole projection of articulated points and their parameter Jacobians.

    Parameters
    ----------
    points : (N, 3) float
        World points p.
    fx, fy, cx, cy, R, t
        The camera (see :func:`pinhole_project`).
    point_group : (N,) int
        Group (body part) of each point.
    twists : (6, T) float
        (ω, v0) of each twist.
    twist_group : (T,) int
        Group whose subtree each twist moves.
    moves : (G, G) int
        ``moves[g, h] != 0``: a twist of group h moves the points of group g.
    twist_column, n_columns : optional
        Output column of each twist (default ``arange(T)``); twists sharing a
        column add up (one parameter placing a left and a right joint).

    Returns
    -------
    xy (N, 2), depth (N,), J (N, 2, K) with ``J[n, :, k] = ∂xy_n/∂θ_k``.
    """
    X = _points(points)
    twists = np.ascontiguousarray(twists, dtype=np.float64)
    n, nt = X.shape[0], twists.shape[1]
    if twists.shape[0] != 6:
        raise ValueError(f"twists must have shape (6, T), got {twists.shape}")
    cols = np.arange(nt) if twist_column is None else np.asarray(twist_column)
    k = int(n_columns if n_columns is not None else (cols.max() + 1 if nt else 0))
    xy, depth, J = np.empty((n, 2)), np.empty(n), np.zeros((n, 2, max(k, 1)))
    if n:
        runtime.ensure()
        _project_articulated(X, _camera(fx, fy, cx, cy, R, t, near),
                             np.ascontiguousarray(point_group, dtype=np.int32), twists,
                             _active(moves, twist_group), np.ascontiguousarray(cols, dtype=np.int32),
                             xy, depth, J)
    return xy, depth, J[:, :, :k]
