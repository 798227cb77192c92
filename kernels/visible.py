"""What of a rasterised mesh is visible, and its visible area with the area's derivative (paper 4.1).

:func:`visible_nodes` is the paper's node visibility from the z-buffer;
:func:`visible_area` adds, in the same kernel launch, the visible triangles
``V_t`` (all three vertices visible), their summed signed area S_a (eq. 2) and
``∂S_a/∂r_i`` for every node (the shoelace derivative of eq. 5–6), which the
area term turns into ``∂S_a/∂x = Σ_i (∂S_a/∂r_i) J_i`` with one matrix product.

Every sum runs in a fixed order (a node gathers over its incident triangles
from :func:`incidence`; no atomics), so results do not depend on the threads.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F32, F64, I32, U8
from .checks import real_array, triangle_indices
from .loops import serial
from .raster import Raster, RasterBatch

__all__ = ["Incidence", "Visibility", "incidence", "visible_area", "visible_nodes"]



@ti.func
def _node_visible(zbuf: F32[1], box: I32[2], b: ti.i32, xy: F64[2], z: F64[1], scale: ti.f32, near: ti.f64,
                  n: ti.i32) -> ti.u8:
    """The farthest z-buffer depth of node n's four surrounding pixel centres in hypothesis b's
    buffer (``box[b]`` = first depth in ``zbuf``, y0, x0, rows, columns; outside the box: +inf)
    against its own depth; see :func:`visible_nodes`."""
    base, y0, x0, height, width = box[b, 0], box[b, 1], box[b, 2], box[b, 3], box[b, 4]
    inf = ti.math.inf
    fx, cx = ti.floor(xy[n, 0]) - x0, ti.ceil(xy[n, 0]) - x0
    fy, cy = ti.floor(xy[n, 1]) - y0, ti.ceil(xy[n, 1]) - y0
    far = ti.f32(-inf)
    for i in ti.static(range(2)):
        for j in ti.static(range(2)):
            px = fx if i == 0 else cx
            py = fy if j == 0 else cy
            d = ti.f32(inf)
            if px >= 0 and px < width and py >= 0 and py < height:
                d = zbuf[base + ti.cast(py, ti.i32) * width + ti.cast(px, ti.i32)]
            far = ti.max(far, d)
    limit = ti.cast(scale * far, ti.f64)
    return ti.cast(z[n] > near and z[n] <= limit, ti.u8)


@lean
@ti.kernel
def _visible(zbuf: F32[1], box: I32[2], xy: F64[2], z: F64[1], scale: ti.f32, near: ti.f64, out: U8[1],
             serial: ti.template()):
    points = z.shape[0] // box.shape[0]
    ti.loop_config(serialize=serial)
    for n in range(z.shape[0]):
        out[n] = _node_visible(zbuf, box, n // points, xy, z, scale, near, n)


@lean
@ti.kernel
def _visible_area(zbuf: F32[1], box: I32[2], xy: F64[2], z: F64[1], scale: ti.f32, near: ti.f64,
                  tri: I32[2], start: I32[1], corner: I32[2], node_vis: U8[1], tri_vis: U8[1],
                  tri_area: F64[1], grad: F64[2], serial: ti.template()):
    """Three passes over B hypotheses (node m = b N + n, triangle b T + t), each parallel:
    nodes (visibility), triangles (V_t, signed area), nodes again (∂S/∂r_n gathered over
    the node's visible incident triangles)."""
    points, triangles = z.shape[0] // box.shape[0], tri.shape[0]
    ti.loop_config(serialize=serial)
    for m in range(z.shape[0]):
        node_vis[m] = _node_visible(zbuf, box, m // points, xy, z, scale, near, m)
    ti.loop_config(serialize=serial)
    for u in range(box.shape[0] * triangles):
        o = (u // triangles) * points
        t = u % triangles
        i0, i1, i2 = tri[t, 0] + o, tri[t, 1] + o, tri[t, 2] + o
        v = node_vis[i0] & node_vis[i1] & node_vis[i2]
        tri_vis[u] = v
        a = ti.f64(0.0)
        if v:
            a = 0.5 * (xy[i0, 0] * (xy[i1, 1] - xy[i2, 1]) + xy[i1, 0] * (xy[i2, 1] - xy[i0, 1])
                       + xy[i2, 0] * (xy[i0, 1] - xy[i1, 1]))
        tri_area[u] = a
    ti.loop_config(serialize=serial)
    for m in range(z.shape[0]):
        b, n = m // points, m % points
        o, ot = b * points, b * triangles
        gx, gy = ti.f64(0.0), ti.f64(0.0)
        for k in range(start[n], start[n + 1]):
            if tri_vis[ot + corner[k, 0]]:
                nxt, prv = corner[k, 1] + o, corner[k, 2] + o
                gx += xy[nxt, 1] - xy[prv, 1]
                gy += xy[prv, 0] - xy[nxt, 0]
        grad[m, 0], grad[m, 1] = 0.5 * gx, 0.5 * gy


@dataclass(frozen=True)
class Incidence:
    """Triangle corners per node, CSR: node n owns the rows ``corner[start[n]:start[n + 1]]``,
    each ``(t, next, previous)``: the triangle and its two other nodes in winding order."""

    start: np.ndarray    # int32 (N + 1,)
    corner: np.ndarray   # int32 (3T, 3)


def incidence(triangles, n_nodes: int) -> Incidence:
    """The corners of ``triangles`` grouped by node (build once per mesh)."""
    triangles = triangle_indices(triangles, n_nodes)
    flat = triangles.ravel()
    order = np.argsort(flat, kind="stable")
    t, c = np.divmod(order, 3)
    start = np.zeros(n_nodes + 1, np.int64)
    np.cumsum(np.bincount(flat, minlength=n_nodes), out=start[1:])
    corner = np.stack([t, triangles[t, (c + 1) % 3], triangles[t, (c + 2) % 3]], 1)
    return Incidence(start.astype(np.int32), np.ascontiguousarray(corner, np.int32))


@dataclass(frozen=True)
class Visibility:
    """What :func:`visible_area` finds."""

    nodes: np.ndarray       # bool (N,)
    triangles: np.ndarray   # bool (T,): V_t, all three vertices visible
    area: float             # Σ signed area of V_t (eq. 2, with its ½), pixels²
    gradient: np.ndarray    # (N, 2) ∂area/∂(x_n, y_n)


def _scale(tol: float) -> float:
    if not tol >= 0:
        raise ValueError(f"tol must be non-negative, got {tol}")
    # (1 + tol) as float32 and the product in float32, as numpy computes
    # ``(1.0 + tol) * float32_depth``; the comparison with ``depth`` in float64
    return float(np.float32(1.0 + tol))


def _zbuffers(raster: Raster | RasterBatch) -> tuple[np.ndarray, np.ndarray]:
    """The depths of every member's box in one float32 array, and the table (B, 5) of
    (first depth, y0, x0, rows, columns) per member."""
    if isinstance(raster, RasterBatch):
        boxes, offsets, zbuf = raster.boxes, raster.offsets[:-1], raster.depth
    else:
        zbuf = raster.box_depth
        if zbuf.dtype != np.float32 or zbuf.ndim != 2:
            raise ValueError(f"raster.box_depth must be a float32 2-D array, got {zbuf.dtype} {zbuf.shape}")
        boxes, offsets = np.array([raster.box]), np.zeros(1, np.int64)
        zbuf = np.append(zbuf.ravel(), np.float32(np.inf))   # an empty box still indexes one pixel
    table = np.stack([offsets, boxes[:, 0], boxes[:, 2], boxes[:, 1] - boxes[:, 0], boxes[:, 3] - boxes[:, 2]], 1)
    return np.ascontiguousarray(zbuf, np.float32), table.astype(np.int32)


def _members(raster, xy, depth):
    """xy (B·N, 2), depth (B·N,) and B, checked against the raster (one or a batch)."""
    batched = isinstance(raster, RasterBatch)
    xy = real_array(xy, "xy", (len(raster), None, 2) if batched else (None, 2))
    depth = real_array(depth, "depth", xy.shape[:-1])
    return xy.reshape(-1, 2), depth.ravel(), (len(raster) if batched else 1)


def visible_nodes(raster: Raster | RasterBatch, xy, depth, *, tol: float = 1e-2, near: float = 0.0) -> np.ndarray:
    """Mesh nodes not hidden by a nearer surface in the z-buffer.

    Parameters
    ----------
    raster : Raster or RasterBatch
        The buffers from :func:`~silpose.kernels.raster.rasterize` of the same mesh
        (a batch: of B placements of it, ``xy`` and ``depth`` with the axis B too).
    xy : float (N, 2) or (B, N, 2)
        Projected nodes (pixels), as given to the rasteriser.
    depth : float (N,) or (B, N)
        Camera-frame ``z`` of the nodes.
    tol : float
        Relative depth tolerance.
    near : float
        Nodes at or nearer than this depth (behind the camera's near plane) are
        not visible.

    Returns
    -------
    bool (N,) or (B, N)

    Notes
    -----
    A node sits between four pixel centres (``floor``/``ceil`` of ``x`` and ``y``).
    It is visible when it is in front of the camera (``z > near``) and
    ``z <= (1 + tol) * max(zbuffer)`` over those four centres, with empty pixels
    and pixels outside the image counting as ``+inf``. Taking the farthest of the
    four makes the rule robust where it matters: a node on the silhouette
    contour always has an empty (or a farther) neighbour, so it is visible, while
    a node behind another part has all four centres covered by the nearer part.
    The tolerance absorbs the node's own surface being sampled up to a pixel
    away (1 % of the depth by default: 3 cm at 3 m). Nodes outside the image
    are visible when in front of the camera (nothing is known to hide them).
    """
    shape = np.shape(depth)
    xy, depth, _ = _members(raster, xy, depth)
    scale = _scale(tol)
    zbuf, table = _zbuffers(raster)
    out = np.empty(len(xy), np.uint8)
    if len(xy):
        runtime.ensure()
        _visible(zbuf, table, xy, depth, scale, float(near), out, serial(len(xy)))
    return out.view(bool).reshape(shape)


def visible_area(raster: Raster | RasterBatch, xy, depth, triangles, *, incident: Incidence | None = None,
                 tol: float = 1e-2, near: float = 0.0) -> Visibility | list[Visibility]:
    """Visible nodes and triangles, the visible triangles' area (eq. 2) and its node derivative.

    Parameters
    ----------
    raster, xy, depth, tol, near
        As :func:`visible_nodes`: one placement of the mesh, or a batch of B.
    triangles : int (T, 3)
        The rasterised mesh's triangles.
    incident : Incidence, optional
        ``incidence(triangles, N)``, built once per mesh by the caller that
        calls this often (default: built here).

    Returns
    -------
    Visibility, or a list of B for a batch (one launch for all)
        ``area`` is ``Σ_{t ∈ V_t} ½ Σ_i x_i (y_{i+1} − y_{i+2})`` (the sign of
        :func:`~silpose.kernels.raster.signed_area`) and ``gradient[n]`` its
        derivative with respect to node n's image point: for each visible
        triangle with n at corner i, ``½ (y_{i+1} − y_{i+2}, x_{i+2} − x_{i+1})``.

    Examples
    --------
    A square of two triangles facing the camera, all visible, area 4 pixels:

    >>> import numpy as np
    >>> from silpose.kernels import rasterize
    >>> xy = np.array([[1, 1], [3, 1], [3, 3], [1, 3]], float)
    >>> tri = np.array([[0, 2, 1], [0, 3, 2]])
    >>> vis = visible_area(rasterize(xy, np.ones(4), tri, (5, 5)), xy, np.ones(4), tri)
    >>> bool(vis.nodes.all()), vis.area
    (True, -4.0)
    """
    batched = isinstance(raster, RasterBatch)
    xy, depth, b = _members(raster, xy, depth)
    n = len(xy) // b if b else 0
    triangles = triangle_indices(triangles, n)
    incident = incident or incidence(triangles, n)
    if incident.start.shape != (n + 1,) or incident.corner.shape != (triangles.size, 3):
        raise ValueError("incident does not belong to these triangles")
    scale = _scale(tol)
    zbuf, table = _zbuffers(raster)
    t = len(triangles)
    node_vis, tri_vis = np.zeros(b * n, np.uint8), np.zeros(b * t, np.uint8)
    tri_area, grad = np.zeros(b * t), np.zeros((b * n, 2))
    if n:
        runtime.ensure()
        _visible_area(zbuf, table, xy, depth, scale, float(near), triangles.reshape(-1, 3), incident.start,
                      incident.corner, node_vis, tri_vis, tri_area, grad, serial(b * t))
    node_vis, tri_vis = node_vis.view(bool).reshape(b, n), tri_vis.view(bool).reshape(b, t)
    area, grad = tri_area.reshape(b, t).sum(1), grad.reshape(b, n, 2)
    out = [Visibility(node_vis[i], tri_vis[i], float(area[i]), grad[i]) for i in range(b)]
    return out if batched else out[0]
