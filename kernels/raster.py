"""Z-buffered triangle rasterisation (paper, Sec. 4.1).

Sminchisescu & Telea compute node visibility and the model's area "using the
frame and z buffers". :func:`rasterize` is that buffer pair: for every pixel the
depth of the nearest surface and the id of the triangle it belongs to (what is
visible in it is :mod:`.visible`'s). :func:`triangle_pixel_area` and
:func:`signed_area` (eq. 2) are numpy steps on it.

Conventions: pixel centres at integer coordinates, ``x`` = column, ``y`` = row
(OpenCV), ``depth`` = camera-frame ``z`` (positive in front of the camera).
"""

import sys
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F32, I32, I64
from .checks import real_array, triangle_indices

__all__ = ["Raster", "RasterBatch", "rasterize", "triangle_pixel_area", "signed_area"]


@dataclass(frozen=True)
class Raster:
    """The frame and z buffers of one rasterisation, kept on the box that can hold surface.

    Attributes
    ----------
    shape : (H, W)
        The image size.
    box : (y0, y1, x0, x1)
        The rows ``y0:y1`` and columns ``x0:x1`` outside which no triangle
        covers a pixel (the projected vertices' bounding box, clipped to the image).
    box_depth : float32 (y1 - y0, x1 - x0)
        Camera-frame ``z`` of the nearest surface at each pixel centre of the
        box, ``+inf`` where no triangle covers the pixel.
    box_id : int32 (y1 - y0, x1 - x0)
        Index of the triangle that owns ``box_depth``, ``-1`` where empty.

    ``depth``, ``triangle_id`` and ``mask`` are the same buffers on the
    whole image, formed when first asked.
    """

    shape: tuple
    box: tuple
    box_depth: np.ndarray
    box_id: np.ndarray

    def _whole(self, box_values, empty) -> np.ndarray:
        out = np.full(self.shape, empty, box_values.dtype)
        y0, y1, x0, x1 = self.box
        out[y0:y1, x0:x1] = box_values
        return out

    @cached_property
    def depth(self) -> np.ndarray:
        """float32 (H, W): ``box_depth`` on the whole image."""
        return self._whole(self.box_depth, np.inf)

    @cached_property
    def triangle_id(self) -> np.ndarray:
        """int32 (H, W): ``box_id`` on the whole image."""
        return self._whole(self.box_id, -1)

    @cached_property
    def mask(self) -> np.ndarray:
        """bool (H, W): pixels covered by at least one triangle (the model silhouette)."""
        return self._whole(self.box_id >= 0, False)

    @cached_property
    def covered(self) -> int:
        """How many pixels a triangle covers: ``mask.sum()``."""
        return int(np.count_nonzero(self.box_id >= 0))

    def covers(self, x, y) -> np.ndarray:
        """bool: is pixel (x, y) covered? For integer arrays inside the image."""
        y0, y1, x0, x1 = self.box
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        out = np.zeros(inside.shape, bool)
        out[inside] = self.box_id[y[inside] - y0, x[inside] - x0] >= 0
        return out


@dataclass(frozen=True)
class RasterBatch:
    """The buffers of B rasterisations (B hypotheses of one mesh), each on its own box.

    Member b is the :class:`Raster` ``batch[b]``, whose ``box_depth`` and
    ``box_id`` are views of ``depth`` and ``ids``: the boxes' pixels row by row,
    box b from ``offsets[b]``, and one empty pixel at the end.
    """

    shape: tuple
    boxes: np.ndarray     # int (B, 4): (y0, y1, x0, x1) of each member
    offsets: np.ndarray   # int (B + 1,)
    depth: np.ndarray     # float32 (offsets[-1] + 1,)
    ids: np.ndarray       # int32 (offsets[-1] + 1,)

    def __len__(self) -> int:
        return len(self.boxes)

    def __getitem__(self, b: int) -> Raster:
        y0, y1, x0, x1 = (int(v) for v in self.boxes[b])
        o, e = int(self.offsets[b]), int(self.offsets[b + 1])
        return Raster(self.shape, (y0, y1, x0, x1), self.depth[o:e].reshape(y1 - y0, x1 - x0),
                      self.ids[o:e].reshape(y1 - y0, x1 - x0))

    def __iter__(self):
        return (self[b] for b in range(len(self)))


# --------------------------------------------------------------------------- kernels
# A pixel's z-buffer entry is one 64-bit key: the float32 bits of its depth in the
# high word (positive floats order like their bit patterns) and the triangle id in
# the low word. ``atomic_min`` on the key keeps the nearest depth and, on an exact
# depth tie, the smaller triangle id: deterministic whatever the thread order.
# _EMPTY is the key of (depth=+inf, id=0xFFFFFFFF), which decodes to (+inf, -1).


@ti.func
def _edge(ax: ti.f32, ay: ti.f32, bx: ti.f32, by: ti.f32):
    """Directed edge a->b in a canonical form: (ox, oy, dx, dy, sign, top_left).

    The edge function is ``sign * (dx * (py - oy) - dy * (px - ox))``, computed from
    the endpoints in lexicographic order whichever way the edge is directed, so
    the two triangles sharing an edge get exactly opposite values (watertight in
    floating point). ``top_left`` says whether pixel centres exactly on the edge
    belong to the triangle (see :func:`rasterize`, Notes).
    """
    s = ti.f32(1.0)
    tl = (by < ay) or (by == ay and bx > ax)
    ox, oy, dx, dy = ax, ay, bx - ax, by - ay
    if bx < ax or (bx == ax and by < ay):
        ox, oy, dx, dy = bx, by, ax - bx, ay - by
        s = -1.0
    return ox, oy, dx, dy, s, tl


@ti.func
def _draw(x0: ti.f32, y0: ti.f32, w0: ti.f32, x1: ti.f32, y1: ti.f32, w1: ti.f32,
          x2: ti.f32, y2: ti.f32, w2: ti.f32, tid: ti.i32, keys: ti.template(),
          base: ti.i32, by0: ti.i32, bx0: ti.i32, bh: ti.i32, bw: ti.i32, cull: ti.f32):
    """Scan one triangle (vertices in front of the near plane, ``w`` = 1/z) into ``keys``.

    The pixels it may touch are those of the box at rows ``by0 .. by0 + bh − 1`` and
    columns ``bx0 .. bx0 + bw − 1``, stored row by row from ``keys[base]``. A triangle
    whose signed area has the sign of ``cull`` (±1; 0 culls nothing) is skipped."""
    o0x, o0y, d0x, d0y, s0, t0 = _edge(x1, y1, x2, y2)   # opposite vertex 0
    o1x, o1y, d1x, d1y, s1, t1 = _edge(x2, y2, x0, y0)   # opposite vertex 1
    o2x, o2y, d2x, d2y, s2, t2 = _edge(x0, y0, x1, y1)   # opposite vertex 2
    twice_area = s2 * (d2x * (y2 - o2y) - d2y * (x2 - o2x))
    if twice_area != 0.0 and twice_area * cull <= 0.0:
        flip = ti.f32(1.0)
        if twice_area < 0.0:        # clockwise in the axes: flip every edge so the inside is > 0
            flip = -1.0
            t0, t1, t2 = not t0, not t1, not t2
        s0, s1, s2 = s0 * flip, s1 * flip, s2 * flip
        inv_area = 1.0 / (twice_area * flip)
        left, right = ti.cast(bx0, ti.f32), ti.cast(bx0 + bw, ti.f32)
        top, bottom = ti.cast(by0, ti.f32), ti.cast(by0 + bh, ti.f32)
        xa = ti.cast(ti.min(ti.max(ti.ceil(ti.min(x0, x1, x2)), left), right), ti.i32)
        xb = ti.cast(ti.min(ti.max(ti.floor(ti.max(x0, x1, x2)), left - 1.0), right - 1.0), ti.i32)
        ya = ti.cast(ti.min(ti.max(ti.ceil(ti.min(y0, y1, y2)), top), bottom), ti.i32)
        yb = ti.cast(ti.min(ti.max(ti.floor(ti.max(y0, y1, y2)), top - 1.0), bottom - 1.0), ti.i32)
        for py in range(ya, yb + 1):
            fy = ti.cast(py, ti.f32)
            for px in range(xa, xb + 1):
                fx = ti.cast(px, ti.f32)
                e0 = s0 * (d0x * (fy - o0y) - d0y * (fx - o0x))
                e1 = s1 * (d1x * (fy - o1y) - d1y * (fx - o1x))
                e2 = s2 * (d2x * (fy - o2y) - d2y * (fx - o2x))
                if (e0 > 0.0 or (e0 == 0.0 and t0)) and (e1 > 0.0 or (e1 == 0.0 and t1)) \
                        and (e2 > 0.0 or (e2 == 0.0 and t2)):
                    inv_z = (e0 * w0 + e1 * w1 + e2 * w2) * inv_area
                    z = 1.0 / inv_z
                    key = (ti.cast(ti.bit_cast(z, ti.i32), ti.i64) << 32) | ti.cast(tid, ti.i64)
                    k = base + (py - by0) * bw + (px - bx0)
                    if key < keys[k]:
                        ti.atomic_min(keys[k], key)


@ti.func
def _cut(xa: ti.f32, ya: ti.f32, za: ti.f32, xb: ti.f32, yb: ti.f32, zb: ti.f32, near: ti.f32):
    """Point where the edge a-b crosses z = near, interpolated in homogeneous (x z, y z, z)."""
    t = (near - za) / (zb - za)
    hx = xa * za + t * (xb * zb - xa * za)
    hy = ya * za + t * (yb * zb - ya * za)
    return hx / near, hy / near


@lean
@ti.kernel
def _raster(xy: F32[2], z: F32[1], tri: I32[2], box: I32[2], near: ti.f32, cull: ti.f32, keys: I64[1]):
    """Triangle t of hypothesis b (thread b T + t) joins the vertices ``b N + tri[t]`` into the
    keys of the hypothesis's box, ``box[b]`` = (first key, y0, x0, rows, columns)."""
    triangles = tri.shape[0]
    points = xy.shape[0] // box.shape[0]
    for m in range(box.shape[0] * triangles):
        b, t = m // triangles, m % triangles
        o = b * points
        i0, i1, i2 = tri[t, 0] + o, tri[t, 1] + o, tri[t, 2] + o
        base, by0, bx0, bh, bw = box[b, 0], box[b, 1], box[b, 2], box[b, 3], box[b, 4]
        behind = ti.cast(z[i0] < near, ti.i32) + ti.cast(z[i1] < near, ti.i32) \
            + ti.cast(z[i2] < near, ti.i32)
        if behind == 0:
            _draw(xy[i0, 0], xy[i0, 1], 1.0 / z[i0], xy[i1, 0], xy[i1, 1], 1.0 / z[i1],
                  xy[i2, 0], xy[i2, 1], 1.0 / z[i2], t, keys, base, by0, bx0, bh, bw, cull)
        elif behind < 3:
            # rotate (i0, i1, i2) -> (a, b, c), keeping the winding, so that a is
            # the odd one out: the only vertex behind (behind == 1) or in front (2)
            a, b, c = i0, i1, i2
            odd1 = (z[i1] < near) == (behind == 1)
            odd2 = (z[i2] < near) == (behind == 1)
            if odd1:
                a, b, c = i1, i2, i0
            elif odd2:
                a, b, c = i2, i0, i1
            abx, aby = _cut(xy[a, 0], xy[a, 1], z[a], xy[b, 0], xy[b, 1], z[b], near)
            acx, acy = _cut(xy[a, 0], xy[a, 1], z[a], xy[c, 0], xy[c, 1], z[c], near)
            wn = 1.0 / near
            if behind == 2:     # a in front: one triangle (a, ab, ac)
                _draw(xy[a, 0], xy[a, 1], 1.0 / z[a], abx, aby, wn, acx, acy, wn,
                      t, keys, base, by0, bx0, bh, bw, 0.0)
            else:               # a behind: the quad (ab, b, c, ac) as two triangles
                _draw(abx, aby, wn, xy[b, 0], xy[b, 1], 1.0 / z[b], xy[c, 0], xy[c, 1],
                      1.0 / z[c], t, keys, base, by0, bx0, bh, bw, 0.0)
                _draw(abx, aby, wn, xy[c, 0], xy[c, 1], 1.0 / z[c], acx, acy, wn,
                      t, keys, base, by0, bx0, bh, bw, 0.0)


_EMPTY = np.int64((0x7F800000 << 32) | 0xFFFFFFFF)
_keys: dict = {}


def _key_buffer(size: int):
    """``size`` int64 keys, all empty: the start of one buffer allocated when a larger one is
    first needed and reused after (the decoding clears what the kernel wrote).

    A numpy array (host memory): the decoding is numpy's, see :func:`rasterize`."""
    if _keys.get("buffer", np.empty(0)).size < size:
        _keys["buffer"] = np.full(size, _EMPTY, np.int64)
    return _keys["buffer"][:size]


def _decode(keys: np.ndarray, out_depth: np.ndarray, out_id: np.ndarray) -> None:
    """Split keys into depth bits and id, then clear them.

    On a little-endian machine an int64 key is the int32 pair (id, depth bits),
    so decoding is two strided copies rather than a kernel launch (measured:
    a Taichi kernel over the box cost ~0.2 ms in launch alone, ~1 ms in all)."""
    if sys.byteorder == "little":
        pair = keys.view(np.int32).reshape(*keys.shape, 2)
        out_id[...] = pair[..., 0]
        out_depth.view(np.int32)[...] = pair[..., 1]
    else:
        out_id[...] = (keys & 0xFFFFFFFF).astype(np.int32)
        out_depth.view(np.int32)[...] = (keys >> 32).astype(np.int32)
    keys[...] = _EMPTY


# --------------------------------------------------------------------------- API


def rasterize(xy, depth, triangles, shape, *, near: float = 1e-3, cull: int = 0) -> Raster | RasterBatch:
    """Rasterise triangles into a z-buffer and a triangle-id buffer.

    Parameters
    ----------
    xy : float (N, 2) or (B, N, 2)
        Projected vertices in pixels: ``x`` = column, ``y`` = row, pixel centres at
        integer coordinates. For a vertex behind the near plane this must still be
        its pinhole projection ``(K X)[:2] / z`` (finite, i.e. ``z != 0``): near-plane
        clipping multiplies it back by ``z``. A leading axis B holds B placements
        of one mesh (hypotheses), rasterised in one launch into B buffers.
    depth : float (N,) or (B, N)
        Camera-frame ``z`` of each vertex (positive in front of the camera).
    triangles : int (T, 3)
        Vertex indices. Both windings are drawn unless ``cull`` says otherwise.
    shape : (H, W)
        Image size.
    near : float
        Near plane ``z = near > 0``.
    cull : {0, 1, -1}
        Skip the triangles whose :func:`signed_area` has this sign (0: draw
        all). For a closed mesh wound counter-clockwise seen from outside (as
        ``engine.superquadric``), back faces have positive signed area in the
        image, so ``cull=1`` draws only front faces: the same mask and
        z-buffer (a back face always lies behind a front face of its part) for
        half the work. Triangles cut by the near plane are never culled.

    Returns
    -------
    Raster or RasterBatch
        ``depth`` (float32, ``+inf`` where empty) and ``triangle_id`` (int32, ``-1``
        where empty), held on the vertices' box (``box_depth``, ``box_id``); for
        batched input a :class:`RasterBatch`, one such member per placement.

    Raises
    ------
    ValueError
        On wrong shapes or dtypes, NaN or infinite input, indices out of range,
        or a non-positive ``near``.

    Notes
    -----
    One Taichi thread per triangle scans the triangle's bounding box, clamped to
    the image, and keeps the nearest surface per pixel with ``atomic_min`` on a
    64-bit key (depth bits, triangle id), so the id always belongs to the winning
    depth and equal depths resolve to the smaller id, independent of scheduling.

    Coverage is decided at pixel centres with the top-left fill rule: a centre on
    an edge belongs to the triangle whose edge is a *top* edge (horizontal, the
    inside below it, i.e. at larger ``y``) or a *left* edge. An axis-aligned
    rectangle with corners at ``(x0, y0)``, ``(x1, y1)`` therefore covers exactly
    the pixels ``x0 <= x < x1``, ``y0 <= y < y1``, and triangles sharing an edge
    cover each pixel on it once: edge functions are evaluated in a canonical
    vertex order, so neighbours get exactly opposite values.

    Depth is perspective-correct: ``1/z`` is interpolated linearly in screen space
    (it is affine there for a planar triangle) and inverted per pixel.

    Triangles with vertices behind the near plane are clipped against it in the
    homogeneous coordinates ``(x z, y z, z)`` (linear in camera space for a pinhole
    camera), giving one or two triangles in front; a triangle wholly behind it is
    dropped. Nothing is ever smeared across the image.

    The keys are held on the bounding box of the vertices only, each
    member's box after the previous one's in one buffer that is allocated
    once and reused: the decoding pass clears it again. Calls are therefore
    not thread-safe. The result keeps that box only (a whole 640 x 480 pair
    of buffers costs more to fill than the kernel takes to draw a body), and
    forms whole-image buffers when asked. One thread per (member, triangle).

    Examples
    --------
    A unit square of two triangles at pixel (1, 1), then two placements of it at once:

    >>> import numpy as np
    >>> xy = np.array([[1, 1], [2, 1], [2, 2], [1, 2]], float)
    >>> tri = np.array([[0, 1, 2], [0, 2, 3]])
    >>> r = rasterize(xy, np.ones(4), tri, (3, 4))
    >>> r.mask.astype(int)
    array([[0, 0, 0, 0],
           [0, 1, 0, 0],
           [0, 0, 0, 0]])
    >>> batch = rasterize(np.stack([xy, xy + (2, 0)]), np.ones((2, 4)), tri, (3, 4))
    >>> [member.covered for member in batch], batch[1].box
    ([1, 1], (1, 3, 3, 4))
    """
    if not near > 0 or not np.isfinite(near):
        raise ValueError(f"near must be a positive finite number, got {near}")
    if cull not in (0, 1, -1):
        raise ValueError(f"cull must be 0, 1 or -1, got {cull!r}")
    height, width = (int(s) for s in shape)
    if height <= 0 or width <= 0:
        raise ValueError(f"shape must be a positive (H, W), got {tuple(shape)}")
    batched = np.ndim(xy) == 3
    xy = real_array(xy, "xy", (None, None, 2) if batched else (None, 2))
    depth = real_array(depth, "depth", xy.shape[:-1])
    if not batched:
        xy, depth = xy[None], depth[None]
    triangles = triangle_indices(triangles, xy.shape[1])
    boxes = _boxes(xy, depth, near, height, width) if len(triangles) else np.zeros((len(xy), 4), np.int64)
    sizes = (boxes[:, 1] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 2])
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    keys = _key_buffer(int(offsets[-1]) + 1)
    if len(triangles) and offsets[-1]:
        runtime.ensure()
        table = np.stack([offsets[:-1], boxes[:, 0], boxes[:, 2], boxes[:, 1] - boxes[:, 0],
                          boxes[:, 3] - boxes[:, 2]], 1).astype(np.int32)
        _raster(xy.reshape(-1, 2).astype(np.float32), depth.ravel().astype(np.float32), triangles, table,
                float(near), float(cull), keys)
    out_depth, out_id = np.empty(keys.size, np.float32), np.empty(keys.size, np.int32)
    _decode(keys, out_depth, out_id)
    out = RasterBatch((height, width), boxes, offsets, out_depth, out_id)
    return out if batched else out[0]


def _boxes(xy, depth, near, height, width) -> np.ndarray:
    """(B, 4) (y0, y1, x0, x1): the box around each member's vertices, clipped to the image,
    or the whole image where near-plane clipping may have made new vertices; (0, 0, 0, 0) if empty."""
    x, y = xy[..., 0], xy[..., 1]       # one coordinate at a time: numpy reduces (B, N, 2) over N ~15x slower
    lo = np.floor(np.stack([x.min(1), y.min(1)], 1))
    hi = np.ceil(np.stack([x.max(1), y.max(1)], 1)) + 1
    clipped = depth.min(1) < near
    lo[clipped], hi[clipped] = 0, (width, height)
    x0, y0 = np.clip(lo[:, 0], 0, width), np.clip(lo[:, 1], 0, height)
    x1, y1 = np.clip(hi[:, 0], 0, width), np.clip(hi[:, 1], 0, height)
    box = np.stack([y0, y1, x0, x1], 1).astype(np.int64)
    box[(y1 <= y0) | (x1 <= x0)] = 0
    return box


def triangle_pixel_area(raster: Raster, n_triangles: int) -> np.ndarray:
    """Pixel-exact visible area of each triangle: the pixels whose z-buffer it owns.

    Parameters
    ----------
    raster : Raster
    n_triangles : int
        Number of triangles ``T`` that were rasterised.

    Returns
    -------
    int64 (T,)
        Summed, it equals ``raster.mask.sum()``.
    """
    n_triangles = int(n_triangles)
    ids = raster.box_id
    owned = ids[ids >= 0]
    if owned.size and owned.max() >= n_triangles:
        raise ValueError(f"raster holds triangle id {owned.max()} >= n_triangles={n_triangles}")
    return np.bincount(owned, minlength=n_triangles).astype(np.int64)


def signed_area(xy, triangles) -> np.ndarray:
    """Signed area of each projected triangle (the summand of eq. 2, halved).

    Parameters
    ----------
    xy : float (N, 2)
        Projected vertices, ``x`` = column, ``y`` = row.
    triangles : int (T, 3)

    Returns
    -------
    float64 (T,)
        ``0.5 * sum_i x_i (y_{i+1} - y_{i+2})``.

    Notes
    -----
    Eq. 2 as printed omits the ½ of the shoelace formula; we keep it so the area is
    in pixels and can be compared with the target silhouette's pixel count
    ``S_g`` (eq. 3). The sign is the paper's: positive when the vertices run
    counter-clockwise *in the (x, y) axes* taken as drawn in a maths plot. With
    ``y`` pointing down the image, as here, that is **clockwise as seen on the
    displayed image**.

    The model area can be measured two ways. Eq. 2 summed over the visible
    triangles (:func:`.visible.visible_area`) is smooth in the vertices, which the
    derivatives eqs. 4–8 need, but it counts overlapping visible triangles twice
    (both sides of a thin part seen edge-on, self-overlap at folds) and drops
    partly hidden triangles entirely. ``raster.mask.sum()`` (or
    :func:`triangle_pixel_area`) counts each covered pixel once and handles partial
    occlusion exactly, but is piecewise constant in the pose: it has no useful
    derivative.
    """
    xy = real_array(xy, "xy", (None, 2))
    triangles = triangle_indices(triangles, len(xy))
    p = xy[triangles]                        # (T, 3, 2)
    x, y = p[..., 0], p[..., 1]
    return 0.5 * (x * (np.roll(y, -1, 1) - np.roll(y, -2, 1))).sum(1)
