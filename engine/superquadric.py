"""Superquadric ellipsoids with Barr's tapering and bending, meshed in angular coordinates.

A part's surface is the superquadric (paper 2.1, [Barr84])

    x = a1 C(η)^e1 C(ω)^e2,   y = a2 S(η)^e1,   z = a3 C(η)^e1 S(ω)^e2,

with C(t)^e = sign(cos t)|cos t|^e (S likewise), η ∈ [-π/2, π/2] and
ω ∈ [-π, π). The long axis is the part's local y. Then tapering along y,
x ← x (1 + τx y/a2), z ← z (1 + τz y/a2), and Barr's bending of the y axis
into an arc of curvature κ in the plane of y and the direction
(cos θ, 0, sin θ). These are the 9 deformable shape parameters x_d of a part:
``a1 a2 a3 e1 e2 taper_x taper_z bend_k bend_dir``.

The mesh is a grid of ``rings`` latitude circles of ``segments`` nodes each,
plus one node at each pole joined by triangle fans, so no triangle degenerates
at the poles. Triangles are counter-clockwise seen from outside (outward
normals by the right-hand rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SHAPE_NAMES = ("a1", "a2", "a3", "e1", "e2", "taper_x", "taper_z", "bend_k", "bend_dir")
SHAPE_LOWER = np.array([0.005, 0.005, 0.005, 0.1, 0.1, -0.9, -0.9, -5.0, -np.pi])
SHAPE_UPPER = np.array([0.6, 0.6, 0.6, 2.0, 2.0, 0.9, 0.9, 5.0, np.pi])


@dataclass(frozen=True)
class AngularGrid:
    """Angular coordinates u_i = (η_i, ω_i) of a part's nodes and its triangles."""

    eta: np.ndarray        # (M,)
    omega: np.ndarray      # (M,)
    triangles: np.ndarray  # (T, 3) int32, counter-clockwise seen from outside

    @property
    def n_nodes(self) -> int:
        return self.eta.size


def angular_grid(rings: int, segments: int) -> AngularGrid:
    """Mesh the (η, ω) domain: ``rings`` interior latitudes × ``segments`` longitudes + 2 poles.

    Node 0 is the south pole (η = -π/2), the last node the north pole. The part
    has ``rings * segments + 2`` nodes and ``2 * rings * segments`` triangles.
    """
    if rings < 1 or segments < 3:
        raise ValueError(f"need rings >= 1 and segments >= 3, got rings={rings}, segments={segments}")
    eta_r = -np.pi / 2 + np.pi * np.arange(1, rings + 1) / (rings + 1)
    omega_s = -np.pi + 2 * np.pi * np.arange(segments) / segments
    eta = np.concatenate([[-np.pi / 2], np.repeat(eta_r, segments), [np.pi / 2]])
    omega = np.concatenate([[0.0], np.tile(omega_s, rings), [0.0]])

    ring = lambda i, j: 1 + i * segments + (j % segments)  # noqa: E731
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
    # With x = cos ω and z = sin ω, increasing ω turns from +x towards +z, i.e.
    # clockwise seen from +y; a → d → c is counter-clockwise seen from outside.
    quads = np.stack([np.stack([a, d, c], -1), np.stack([a, c, b], -1)], 2).reshape(-1, 3)
    js = np.arange(segments)
    south = np.stack([np.zeros(segments, int), ring(0, js), ring(0, js + 1)], -1)
    north_pole = rings * segments + 1
    north = np.stack([np.full(segments, north_pole), ring(rings - 1, js + 1),
                      ring(rings - 1, js)], -1)
    tris = np.concatenate([south, quads, north]).astype(np.int32)
    return AngularGrid(eta, omega, tris)


def _spow(v: np.ndarray, e: float) -> np.ndarray:
    return np.sign(v) * np.abs(v) ** e


def surface(shape: np.ndarray, grid: AngularGrid) -> np.ndarray:
    """Points D_p(x_d, u_i) of one part in its own frame, (M, 3), for 9 shape parameters."""
    a1, a2, a3, e1, e2, tx, tz, k, theta = np.asarray(shape, dtype=np.float64)
    ce, se = np.cos(grid.eta), np.sin(grid.eta)
    ce[[0, -1]] = 0.0  # exact poles
    cw, sw = np.cos(grid.omega), np.sin(grid.omega)
    x = a1 * _spow(ce, e1) * _spow(cw, e2)
    y = a2 * _spow(se, e1)
    z = a3 * _spow(ce, e1) * _spow(sw, e2)
    # Tapering along the long axis (Barr 1984, eq. for "tapering").
    x = x * (1.0 + tx * y / a2)
    z = z * (1.0 + tz * y / a2)
    # Bending of the y axis with curvature k in the plane of y and d = (cos θ, 0, sin θ).
    # Written with sinc so that k → 0 is the identity, smoothly.
    ct, st = np.cos(theta), np.sin(theta)
    u = x * ct + z * st
    v = -x * st + z * ct
    g = y * k
    sin_over_k = y * np.sinc(g / np.pi)                       # sin(ky)/k
    one_minus_cos_over_k = y * np.sin(g / 2) * np.sinc(g / (2 * np.pi))  # (1-cos ky)/k
    u_b = u * np.cos(g) + one_minus_cos_over_k
    y_b = sin_over_k - u * np.sin(g)
    return np.stack([u_b * ct - v * st, y_b, u_b * st + v * ct], axis=-1)


def signed_volume(points: np.ndarray, triangles: np.ndarray) -> float:
    """Volume enclosed by a closed mesh, positive when its triangles face outward."""
    p = points[triangles]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)
