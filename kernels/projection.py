"""Pinhole projection of many points, and the image Jacobians of articulated points.

Conventions as OpenCV: camera frame x right, y down, z forward; world point X
maps to ``c = R X + t`` and to the pixel ``(fx c_x/c_z + cx, fy c_y/c_z + cy)``.

A point p of an articulated chain moved by a twist (ω, v0), i.e. with
velocity ω × p + v0, has the image derivative C (ω × p + v0) with
C = ∂r/∂p the 2×3 projection Jacobian (paper eq. 12–13 need these J_i).
:func:`project_articulated` places every point of a rigid group by its
group's frame, projects it and evaluates J_i for every twist whose subtree
holds the point, in one kernel parallel over points; the twists that fill
one column of one group's points are summed beforehand (the velocity is
linear in them), so each Jacobian entry is written once. Which twists move
which points (:func:`articulation`) is built once per point set.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F64, I32
from .checks import real_array
from .loops import serial



@ti.func
def _pinhole(X: F64[2], n: ti.i32, cam: F64[2], k: ti.i32, xy: F64[2], depth: F64[1]):
    """Project point n through camera k into xy/depth; return its 2×3 Jacobian (zero at or behind ``near``).

    Row k of ``cam`` packs R (row-major, 9), t (3), fx, fy, cx, cy and near (17 values):
    one kernel argument instead of five (each costs launch time), one row per camera."""
    c = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
    for i in ti.static(range(3)):
        c[i] = cam[k, 3 * i] * X[n, 0] + cam[k, 3 * i + 1] * X[n, 1] + cam[k, 3 * i + 2] * X[n, 2] + cam[k, 9 + i]
    depth[n] = c[2]
    C = ti.Matrix.zero(ti.f64, 2, 3)
    if c[2] != 0.0:
        iz = 1.0 / c[2]
        u, v = c[0] * iz, c[1] * iz
        xy[n, 0] = cam[k, 12] * u + cam[k, 14]
        xy[n, 1] = cam[k, 13] * v + cam[k, 15]
        if c[2] > cam[k, 16]:
            for j in ti.static(range(3)):
                C[0, j] = cam[k, 12] * iz * (cam[k, j] - u * cam[k, 6 + j])
                C[1, j] = cam[k, 13] * iz * (cam[k, 3 + j] - v * cam[k, 6 + j])
    else:
        xy[n, 0] = ti.math.nan
        xy[n, 1] = ti.math.nan
    return C


@lean
@ti.kernel
def _project(X: F64[2], cam: F64[2], want_jacobian: ti.i32, xy: F64[2], depth: F64[1], J: F64[3]):
    for n in range(X.shape[0]):
        C = _pinhole(X, n, cam, 0, xy, depth)
        if want_jacobian != 0:
            for r, j in ti.static(ti.ndrange(2, 3)):
                J[n, r, j] = C[r, j]


@lean
@ti.kernel
def _project_articulated(local: F64[2], frame: F64[2], cam: F64[2], twist: F64[2], point_group: I32[1],
                         column: I32[2], X: F64[2], xy: F64[2], depth: F64[1], C: F64[3], J: F64[3],
                         jacobian: ti.template(), serial: ti.template()):
    """Point m = b N + n is point n of hypothesis b (N = ``point_group.shape[0]``, B = ``twist.shape[0]``);
    of group g it is ``frame[b G + g]`` (3×4, row-major: R | o) applied to ``local[n]`` (or to
    ``local[m]`` when ``local`` holds every hypothesis's points). ``column[g]``: how many Jacobian
    columns group g's twists fill, then those columns; ``cam``: the camera (17 values, see
    :func:`_pinhole`); ``twist[b]``: per group g and slot j the summed twist (ω, v0) of the column
    ``column[g, 1 + j]``. A point writes its world position, image point and camera Jacobian, and
    (``jacobian``) visits only its group's columns of J, writing each once; the rest of J stays zero.
    ``cam`` holds one camera for all hypotheses or one per hypothesis (row b)."""
    slots = column.shape[1] - 1
    points, groups = point_group.shape[0], column.shape[0]
    shared = local.shape[0] == points
    ti.loop_config(serialize=serial)
    for m in range(X.shape[0]):
        b, n = m // points, m % points
        g = point_group[n]
        f = b * groups + g
        q = n if shared else m
        for i in ti.static(range(3)):
            X[m, i] = (frame[f, 4 * i] * local[q, 0] + frame[f, 4 * i + 1] * local[q, 1]
                       + frame[f, 4 * i + 2] * local[q, 2] + frame[f, 4 * i + 3])
        Cn = _pinhole(X, m, cam, ti.min(b, cam.shape[0] - 1), xy, depth)
        for r, j in ti.static(ti.ndrange(2, 3)):
            C[m, r, j] = Cn[r, j]
        if ti.static(jacobian):
            px, py, pz = X[m, 0], X[m, 1], X[m, 2]
            for j in range(column[g, 0]):
                col = column[g, 1 + j]
                s = 6 * (g * slots + j)
                wx, wy, wz = twist[b, s], twist[b, s + 1], twist[b, s + 2]
                vx = wy * pz - wz * py + twist[b, s + 3]
                vy = wz * px - wx * pz + twist[b, s + 4]
                vz = wx * py - wy * px + twist[b, s + 5]
                for r in ti.static(range(2)):
                    J[m, r, col] = Cn[r, 0] * vx + Cn[r, 1] * vy + Cn[r, 2] * vz


@dataclass(frozen=True)
class Articulation:
    """Which twists move which points, into which Jacobian column (see :func:`articulation`)."""

    point_group: np.ndarray  # (N,) int32
    column: np.ndarray       # (G, 1 + A) int32: per group, how many columns its twists fill, then those (ascending)
    twist: np.ndarray        # (G·A, D) int: per group and slot, the twists summed there; T pads (a zero twist)
    n_twists: int            # T
    n_columns: int           # K

    def slot_twists(self, twists) -> np.ndarray:
        """(..., G·A, 6): per group and slot, the sum of its twists (ω, v0), from ``twists`` (..., 6, T)."""
        twists = np.asarray(twists, dtype=np.float64)
        if twists.shape[-2:] != (6, self.n_twists):
            raise ValueError(f"twists must have shape (6, {self.n_twists}), got {twists.shape}")
        motion = np.zeros((*twists.shape[:-2], self.n_twists + 1, 6))    # row T: the zero twist
        motion[..., :-1, :] = np.swapaxes(twists, -1, -2)
        return motion.take(self.twist, -2).sum(-2)

    def twist_matrix(self, twists) -> np.ndarray:
        """(..., G, 6, K) T_g: the summed twist (ω, v0) that moves group g, per column (0 where none),
        from ``twists`` (..., 6, T).

        A point p of group g then has ∂p/∂θ_k = ω_k × p + v_k, the columns of T_g."""
        G, width = self.column.shape
        summed = self.slot_twists(twists)
        lead = summed.shape[:-2]
        summed = summed.reshape(*lead, G, width - 1, 6)
        g, j = np.nonzero(np.arange(width - 1) < self.column[:, :1])
        T = np.zeros((*lead, G, max(self.n_columns, 1), 6))
        T[..., g, self.column[g, 1 + j], :] = summed[..., g, j, :]
        return np.ascontiguousarray(np.swapaxes(T[..., :self.n_columns, :], -1, -2))


def articulation(point_group, twist_group, moves, twist_column=None, n_columns=None) -> Articulation:
    """The static layout of :func:`project_articulated`: build it once per point and twist set.

    Parameters
    ----------
    point_group : (N,) int
        Group (body part) of each point.
    twist_group : (T,) int
        Group whose subtree each twist moves.
    moves : (G, G) int
        ``moves[g, h] != 0``: a twist of group h moves the points of group g.
    twist_column, n_columns : optional
        Output column of each twist (default ``arange(T)``; -1: none); twists
        sharing a column add up (one parameter placing a left and a right joint).
    """
    group = np.asarray(twist_group, dtype=int)
    nt = group.size
    col = np.arange(nt) if twist_column is None else np.asarray(twist_column, dtype=int)
    k = int(n_columns if n_columns is not None else (col.max() + 1 if nt else 0))
    moving = np.asarray(moves)[:, group] != 0                          # (G, T)
    pg = np.ascontiguousarray(point_group, dtype=np.int32)
    if col.size and col.max() >= k:
        raise ValueError(f"twist_column must be below n_columns = {k}")
    if pg.size and (pg.min() < 0 or pg.max() >= moving.shape[0]):
        raise ValueError(f"point_group must index the {moving.shape[0]} groups of moves")
    used = np.flatnonzero(col >= 0)
    fills = np.zeros((moving.shape[0], max(k, 1), nt), bool)           # [g, c, t]: t fills column c of g
    fills[:, col[used], used] = moving[:, used]
    filled = fills.any(2)
    g, c = np.nonzero(filled)                                          # per group, ascending columns
    slot = np.arange(g.size) - np.searchsorted(g, g)
    column = np.zeros((moving.shape[0], 1 + max(slot.max(initial=0) + 1, 1)), np.int32)
    column[:, 0] = filled.sum(1)
    column[g, 1 + slot] = c
    d = max(int(fills.sum(2).max(initial=0)), 1)
    order = np.argsort(~fills[g, c], axis=1, kind="stable")[:, :d]     # the column's twists first
    twist = np.full((moving.shape[0], column.shape[1] - 1, d), nt)
    twist[g, slot] = np.where(np.arange(d) < fills[g, c].sum(1)[:, None], order, nt)
    return Articulation(pg, column, twist.reshape(-1, d), nt, k)


def _camera(fx, fy, cx, cy, R, t, near) -> np.ndarray:
    """(C, 17) rows of :func:`_pinhole`: one camera (scalars, R (3, 3), t (3,)), or C cameras
    (R (C, 3, 3), t (C, 3), the others scalars or (C,))."""
    intrinsics = np.broadcast_arrays(*(np.asarray(v, np.float64).reshape(-1) for v in (fx, fy, cx, cy, near)))
    parts = [np.asarray(R, np.float64).reshape(-1, 9), np.asarray(t, np.float64).reshape(-1, 3),
             np.stack(intrinsics, 1)]
    n = max(len(p) for p in parts)
    return np.concatenate([np.broadcast_to(p, (n, p.shape[1])) for p in parts], 1)


def pinhole_project(points, fx, fy, cx, cy, R, t, *, near=1e-3, jacobian=False):
    """Image points (N, 2), camera depths (N,) and, if asked, ∂xy/∂X (N, 2, 3) of world points.

    Points behind the camera keep their pinhole projection ``(K X)[:2] / z``
    (what near-plane clipping in the rasterizer needs); ``xy`` is NaN only
    where ``z == 0``. Jacobian rows are 0 for points at or behind ``near``.
    """
    X = real_array(points, "points", ("N", 3), finite=False)
    n = X.shape[0]
    xy, depth = np.empty((n, 2)), np.empty(n)
    J = np.zeros((n, 2, 3) if jacobian else (1, 2, 3))
    cam = _camera(fx, fy, cx, cy, R, t, near)
    if len(cam) != 1:
        raise ValueError(f"pinhole_project takes one camera, got {len(cam)}")
    if n:
        runtime.ensure()
        _project(X, cam, int(jacobian), xy, depth, J)
    return xy, depth, (J if jacobian else None)


def project_articulated(local, rotation, origin, fx, fy, cx, cy, R, t, *, articulation: Articulation, twists,
                        near=1e-3, jacobian: bool = True):
    """World points of rigid groups, their pinhole projection, and their parameter Jacobians.

    Parameters
    ----------
    local : (N, 3) or (B, N, 3) float
        Each point in its group's frame (``articulation.point_group``); one set
        for every hypothesis, or one per hypothesis.
    rotation, origin : (G, 3, 3), (G, 3) float, or (B, G, 3, 3), (B, G, 3)
        The groups' frames: point n of group g is at ``rotation[g] @ local[n] + origin[g]``.
        A leading axis B holds B hypotheses (poses), all placed and projected
        in one launch; every output then has that axis too.
    fx, fy, cx, cy, R, t
        The camera (see :func:`pinhole_project`), or one per hypothesis (a leading axis B on
        each: ``R`` (B, 3, 3), ``t`` (B, 3), the others (B,)), such as B views of one pose.
    articulation : Articulation
        Which twists move which points, into which column (:func:`articulation`).
    twists : (6, T) or (B, 6, T) float
        (ω, v0) of each twist.
    jacobian : bool
        Also J (else ``None``, and no (N, 2, K) array is made).

    Returns
    -------
    X (N, 3) world points, xy (N, 2), depth (N,), C (N, 2, 3) = ∂xy_n/∂X (0 at or
    behind ``near``) and J (N, 2, K) with ``J[n, :, k] = ∂xy_n/∂θ_k``; each with a
    leading axis B for batched frames.
    """
    art = articulation
    groups, n = art.column.shape[0], art.point_group.shape[0]
    batched = np.ndim(rotation) == 4
    rotation = np.asarray(rotation, dtype=np.float64)
    b = rotation.shape[0] if batched else 1
    lead = (b,) if batched else ()
    P = np.asarray(local, dtype=np.float64)
    if P.ndim not in ((2, 3) if batched else (2,)) or P.shape[-2] != n or P.ndim == 3 and P.shape[0] != b:
        raise ValueError(f"local must have the articulation's {n} rows, got shape {P.shape}")
    P = real_array(P.reshape(-1, 3), "local", (None, 3), finite=False)
    rotation = real_array(rotation, "rotation", (*lead, groups, 3, 3), finite=False).reshape(b, groups, 3, 3)
    origin = real_array(origin, "origin", (*lead, groups, 3), finite=False).reshape(b, groups, 3)
    frame = np.concatenate([rotation, origin[..., None]], axis=3).reshape(b * groups, 12)
    twist = np.ascontiguousarray(art.slot_twists(np.asarray(twists, np.float64).reshape(b, 6, -1)).reshape(b, -1))
    k = art.n_columns
    X, xy, depth, C = np.empty((b * n, 3)), np.empty((b * n, 2)), np.empty(b * n), np.empty((b * n, 2, 3))
    J = np.zeros((b * n, 2, max(k, 1)) if jacobian else (1, 2, 1))
    cam = _camera(fx, fy, cx, cy, R, t, near)
    if len(cam) not in (1, b):
        raise ValueError(f"got {len(cam)} cameras for {b} hypotheses: give one, or one per hypothesis")
    if n:
        runtime.ensure()
        _project_articulated(P, frame, cam, twist, art.point_group, art.column, X, xy, depth, C, J,
                             bool(jacobian), serial(b * n))
    out = (X, xy, depth, C) + ((J[:, :, :k],) if jacobian else ())
    out = tuple(a.reshape(*lead, n, *a.shape[1:]) for a in out)
    return out if jacobian else out + (None,)
