"""Sampling a distance field with its first and second derivatives (paper, Sec. 4.2).

The attraction term evaluates the silhouette's distance transform ``D`` at the
projected nodes, ``e_si = D(r_i(x))`` (eq. 10); its gradient and Hessian need
``dD/dr`` and ``d2D/dr2`` there too. :func:`sample_field` gives all three from a
C1 bicubic interpolant of the pixel grid.
"""

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F32, F64
from .checks import real_array
from .loops import serial

__all__ = ["sample_field"]


@ti.func
def _keys(t: ti.f64):
    """Catmull-Rom (Keys, a = -1/2) weights of nodes -1, 0, 1, 2 and their 1st, 2nd derivatives."""
    t2 = t * t
    t3 = t2 * t
    w = ti.Vector([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2]) * 0.5
    d = ti.Vector([-3 * t2 + 4 * t - 1, 9 * t2 - 10 * t, -9 * t2 + 8 * t + 1, 3 * t2 - 2 * t]) * 0.5
    dd = ti.Vector([-6 * t + 4, 18 * t - 10, -18 * t + 8, 6 * t - 2]) * 0.5
    return w, d, dd


@lean
@ti.kernel
def _sample(field: F32[2], pts: F64[2], hessian: ti.template(),
            val: F64[1], grad: F64[2],
            hess: F64[3], serial: ti.template()):
    height, width = field.shape[0], field.shape[1]
    ti.loop_config(serialize=serial)
    for n in range(pts.shape[0]):
        px, py = pts[n, 0], pts[n, 1]
        cx = ti.min(ti.max(px, 0.0), ti.cast(width - 1, ti.f64))
        cy = ti.min(ti.max(py, 0.0), ti.cast(height - 1, ti.f64))
        ix = ti.max(ti.min(ti.cast(ti.floor(cx), ti.i32), width - 2), 0)
        iy = ti.max(ti.min(ti.cast(ti.floor(cy), ti.i32), height - 2), 0)
        wx, dx, ddx = _keys(cx - ix)
        wy, dy, ddy = _keys(cy - iy)
        f = ti.f64(0.0)
        fx = ti.f64(0.0)
        fy = ti.f64(0.0)
        fxx = ti.f64(0.0)
        fxy = ti.f64(0.0)
        fyy = ti.f64(0.0)
        for a in ti.static(range(4)):
            row = ti.min(ti.max(iy + a - 1, 0), height - 1)
            for b in ti.static(range(4)):
                s = ti.cast(field[row, ti.min(ti.max(ix + b - 1, 0), width - 1)], ti.f64)
                f += wy[a] * wx[b] * s
                fx += wy[a] * dx[b] * s
                fy += dy[a] * wx[b] * s
                if ti.static(hessian):
                    fxx += wy[a] * ddx[b] * s
                    fxy += dy[a] * dx[b] * s
                    fyy += ddy[a] * wx[b] * s
        # outside the image: f is taken at the clamped point, which does not move
        # along an axis on which the point is outside; add the distance to the image
        ox, oy = px - cx, py - cy
        if ox != 0.0:
            fx, fxx, fxy = 0.0, 0.0, 0.0
        if oy != 0.0:
            fy, fyy, fxy = 0.0, 0.0, 0.0
        r = ti.sqrt(ox * ox + oy * oy)
        if r > 0.0:
            nx, ny = ox / r, oy / r
            f += r
            fx += nx
            fy += ny
            if ox != 0.0 and oy != 0.0:       # beyond a corner: Hessian of |p - corner|
                fxx += (1.0 - nx * nx) / r
                fxy += -nx * ny / r
                fyy += (1.0 - ny * ny) / r
        val[n] = f
        grad[n, 0], grad[n, 1] = fx, fy
        if ti.static(hessian):
            hess[n, 0, 0], hess[n, 0, 1], hess[n, 1, 0], hess[n, 1, 1] = fxx, fxy, fxy, fyy


def sample_field(field, points, *, hessian: bool = True):
    """Value, gradient and (if asked) Hessian of a field's bicubic interpolant at points.

    Parameters
    ----------
    field : float (H, W)
        A finite field on the pixel grid, e.g. the distance transform ``D`` of the
        silhouette (eq. 10-11). Converted to float32.
    points : float (N, 2)
        ``(x, y)`` = (column, row), pixel centres at integer coordinates; any
        finite value, inside the image or not.
    hessian : bool
        Also the second derivatives (``False``: ``hess`` is None, for a
        third less work).

    Returns
    -------
    value : float64 (N,)
    grad : float64 (N, 2)
        ``(d/dx, d/dy)``.
    hess : float64 (N, 2, 2) or None
        ``[[d2/dx2, d2/dxdy], [d2/dydx, d2/dy2]]`` (symmetric).

    Raises
    ------
    ValueError
        On wrong shapes, an empty field, NaN or infinite values in the field
        (the distance transform of an empty silhouette is ``+inf`` everywhere:
        there is nothing to attract to) or NaN/infinite points.

    Notes
    -----
    The interpolant is the separable Catmull-Rom cubic (Keys' convolution
    kernel with a = -1/2): it passes through the pixel values, reproduces
    quadratics, and is C1, so value and gradient are continuous everywhere
    while the Hessian is piecewise (it jumps across pixel-cell borders). The
    grid is extended by replicating its border pixels for the 4 x 4 stencil.

    Outside the rectangle ``[0, W-1] x [0, H-1]`` the field is continued as
    ``f(c) + |p - c|`` with ``c`` the nearest point of the rectangle: continuous
    (C0) across the border, growing like a distance, with finite derivatives of
    that expression (its gradient is not continuous across the border).

    One Taichi thread per point.

    Examples
    --------
    The interpolant reproduces a linear ramp, its slope and its zero curvature:

    >>> import numpy as np
    >>> field = np.tile(np.arange(6, dtype=np.float32), (4, 1))     # f(x, y) = x
    >>> value, grad, hess = sample_field(field, [[2.5, 1.5]])
    >>> value, grad, hess.ravel()
    (array([2.5]), array([[1., 0.]]), array([0., 0., 0., 0.]))
    """
    field = np.asarray(field)
    if field.ndim != 2 or field.size == 0:
        raise ValueError(f"field must be a non-empty (H, W) array, got shape {field.shape}")
    field = real_array(field, "field", (None, None), dtype=np.float32, finite=False)
    if not np.isfinite(field).all():
        raise ValueError("field contains NaN or infinite values (an empty silhouette's distance "
                         "transform is +inf everywhere); nothing to sample")
    points = real_array(points, "points", (None, 2))
    n = len(points)
    value, grad, hess = np.empty(n), np.empty((n, 2)), np.empty((n, 2, 2) if hessian else (1, 2, 2))
    if n:
        runtime.ensure()
        _sample(field, points, bool(hessian), value, grad, hess, serial(n))
    return value, grad, (hess if hessian else None)
