"""The node Jacobians J_i = ∂r_i/∂x of eq. 12–13, kept as factors.

A node p_i of part g moves under the twist (ω_k, v_k) of parameter k (the sum
of the twists that parameter drives and that move part g) with velocity
ω_k × p_i + v_k, so

    J_i = C_i [−[p_i]×  I] T_g,

with C_i = ∂r/∂p the camera's 2×3 Jacobian at p_i and T_g (6×K) the twists
that move part g, one column per parameter (zero for parameters that do not
move it). The likelihood only needs products with the J_i:

* ``normal_equations``: the Gauss–Newton sums g = Σ_m r_m A_m and
  H = Σ_m A_mᵀ A_m over rows A_m = b_mᵀ J_i(m) (the attraction, eq. 12–13,
  and the explanation term); with the rows of :func:`vjp_rows`, g is
  Σ_i a_iᵀ J_i over all nodes (the area gradient, eq. 5–6).

With c = C_iᵀ b and the wrench s = (p_i × c, c), a row is A = sᵀ T_g, so
those sums become per-part sums of s and s sᵀ (6 and 6×6 numbers; one kernel
launch for several sets of rows) followed by one product with the T_g:
O(N·36 + G·K²) work and no (N, 2, K) array (3.3 MB for the default body) to
write and read back. Shape parameters x_d deform their part, which no twist
describes: when they are among the columns, their columns come as dense
``extra`` columns and the sums use explicit rows. ``dense`` is the explicit
(N, 2, K) array, for tests, benchmarks and the second-order area term.
"""

from __future__ import annotations

from functools import cached_property
from typing import Callable

import numpy as np

from silpose.kernels import gauss_newton, wrench_blocks


def _wrenches(points, C, b) -> np.ndarray:
    """(M, 6) s = (p × c, c), c = Cᵀ b, for points (M, 3), C (M, 2, 3), b (M, 2)."""
    c = C[:, 0] * b[:, :1] + C[:, 1] * b[:, 1:]
    return np.concatenate([np.cross(points, c), c], axis=1)


def vjp_rows(a):
    """The rows ``(nodes, b, r)`` whose gradient sum is Σ_i a_iᵀ J_i: the nodes where a (N, 2) is not zero."""
    a = np.asarray(a, dtype=np.float64)
    nodes = np.flatnonzero((a[:, 0] != 0) | (a[:, 1] != 0))
    return nodes, np.take(a, nodes, axis=0), np.ones(nodes.size)


class NodeJacobian:
    """J_i of every node as C_i [−[p_i]× I] T_g(i) (+ dense columns for shape parameters).

    Parameters
    ----------
    points : (N, 3) world nodes p_i.
    camera : (N, 2, 3) C_i = ∂r/∂p (zero rows behind the near plane).
    part : (N,) int, the part of each node.
    twist : callable returning T_g (G, 6, K), per part the summed twist (ω, v0) of
        each column (:meth:`~silpose.kernels.projection.Articulation.twist_matrix`;
        formed when first needed).
    extra : (N, 2, K) or None: the columns no twist describes (zero elsewhere).
    dense : callable returning the explicit (N, 2, K) Jacobian.
    batch : (points (B·N, 3), camera (B·N, 2, 3), offset), optional: the batch-wide
        arrays of which ``points`` and ``camera`` are the rows ``offset .. offset + N − 1``
        (:func:`~silpose.engine.projection.project_models`), so that
        :func:`normal_equations` sums the rows of all members in one launch.
    """

    def __init__(self, points, camera, part, twist: Callable[[], np.ndarray], *, extra=None,
                 dense: Callable[[], np.ndarray], batch=None):
        self.points, self.camera, self.part, self.extra = points, camera, part, extra
        self._twist, self._dense = twist, dense
        self.batch = (points, camera, 0) if batch is None else batch

    @cached_property
    def twist(self) -> np.ndarray:
        """(G, 6, K) T_g."""
        return self._twist()

    @property
    def n_columns(self) -> int:
        return self.twist.shape[2]

    @cached_property
    def dense(self) -> np.ndarray:
        """(N, 2, K) the J_i themselves."""
        return self._dense()

    def rows(self, nodes, b) -> np.ndarray:
        """(M, K) explicit rows b_mᵀ J_i(m) for node indices ``nodes`` (M,) and directions b (M, 2)."""
        nodes = np.asarray(nodes)
        s = _wrenches(self.points[nodes], self.camera[nodes], b)
        gid = self.part[nodes]
        A = np.empty((nodes.size, self.n_columns))
        for g in np.unique(gid):
            here = gid == g
            A[here] = s[here] @ self.twist[g]
        if self.extra is not None:
            E = self.extra[nodes]
            A += E[:, 0] * b[:, :1] + E[:, 1] * b[:, 1:]
        return A

    def normal_equations(self, *row_sets) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per row set ``(nodes, b, r)``: g = Σ_m r_m A_m and H = Σ_m A_mᵀ A_m, A_m = b_mᵀ J_i(m).

        ``nodes`` (M,) may repeat (two rows of one node) and come in any order;
        ``b`` (M, 2), ``r`` (M,). All sets share one kernel launch (:func:`normal_equations`).
        """
        return normal_equations([(self, row_sets)])[0]


def normal_equations(requests) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """:meth:`NodeJacobian.normal_equations` of several Jacobians, ``[(jacobian, row_sets), ...]``.

    The rows of every set of every Jacobian that shares one batch (the members
    of :func:`~silpose.engine.projection.project_models`) go through one kernel
    launch: in (set, part) order as the blocks of :func:`~silpose.kernels.wrench_blocks`
    (a set is sorted by part only if it is not), their nodes shifted to the batch's rows.
    Each member's sums are the same numbers as its own launch would give (every
    block is summed in order).
    """
    out = [None] * len(requests)
    shared: dict = {}                   # id of the batch's points → the requests on it
    for q, (jac, row_sets) in enumerate(requests):
        sets = [(np.asarray(n), np.asarray(b, dtype=np.float64), np.asarray(r, dtype=np.float64))
                for n, b, r in row_sets]
        if jac.extra is not None:
            out[q] = [gauss_newton(jac.rows(n, b), r) for n, b, r in sets]
        elif sets:
            shared.setdefault(id(jac.batch[0]), []).append((q, jac, sets))
        else:
            out[q] = []
    for group in shared.values():
        points, camera, _ = group[0][1].batch
        G = group[0][1].twist.shape[0]
        rows = []
        for _, jac, sets in group:
            for n, b, r in sets:
                part = jac.part[n]
                if np.any(part[1:] < part[:-1]):   # rows in node order are in part order (parts are contiguous)
                    order = np.argsort(part, kind="stable")
                    n, b, r, part = n[order], np.take(b, order, axis=0), r[order], part[order]
                rows.append((n + jac.batch[2], b, r, len(rows) * G + part))
        nodes, b, r, block = (np.concatenate(column) for column in zip(*rows))
        start = np.searchsorted(block, np.arange(len(rows) * G + 1))
        w, Q = wrench_blocks(points, camera, nodes, b, r, start)
        twist = np.stack([jac.twist for _, jac, sets in group for _ in sets])    # (S, G, 6, K), per set
        S, K = len(twist), twist.shape[3]
        T = twist.reshape(S, G * 6, K)
        g = (w.reshape(S, 1, G * 6) @ T)[:, 0]
        H = T.transpose(0, 2, 1) @ (Q.reshape(S, G, 6, 6) @ twist).reshape(S, G * 6, K)
        i = 0
        for q, _, sets in group:
            out[q] = list(zip(g[i:i + len(sets)], H[i:i + len(sets)]))
            i += len(sets)
    return out
