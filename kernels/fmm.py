"""Fast marching of a distance front (Sethian 1996), with the nearest seed carried along.

One serialised Taichi kernel evolves the narrow band outward from a set of seed
pixels in order of increasing arrival value; everything the engine needs is a
thin wrapper over :func:`march`:

* :func:`distance_transform` -- distance to a mask, the field ``D`` of eq. (10)-(11);
* :func:`inward_distance` -- distance to the background inside a mask, ``D_1`` of sec. 5;
* :func:`march` itself -- arbitrary seeds with arbitrary initial values and an
  optional stop value (the re-inflation of sec. 5 starts from ``-D_1`` on the
  skeleton and stops at 0), returning the nearest seed of every pixel so that
  any per-seed label or value (the boundary parameter ``U`` of the augmented
  FMM) travels with the front: :meth:`March.carry`;
* :func:`collapse` -- the AFMM skeleton measure: how much boundary collapses
  between 4-neighbours' fronts.

Two deliberate deviations from the textbook FMM, both measured (DESIGN.md,
"Figures measured"; 2 cores, 640x480, person-sized mask):

1. **Update.** The first-order upwind update of eq. (11) gave a mean error of
   0.43-0.47 px and a maximum of 1.3 px against the exact Euclidean transform,
   missing the targets (mean <= 0.30, max <= 1.0). Instead, each pixel carries
   the seed its value came from, and the value a frozen pixel offers a
   neighbour ``n`` is the exact ``v(s) + |n - s|`` for that seed ``s`` -- the
   refinement Telea describes for the AFMM (the "vector" propagation of
   Danielsson-type transforms, over the 8-neighbourhood). Values are therefore
   exact distances to *some* seed; errors only occur where the true nearest
   seed does not reach a pixel through a neighbour, and are small.
2. **Queue.** The narrow band is an untidy bucket queue (Yatziv, Bartesaghi &
   Sapiro 2006): buckets of ``bucket`` px (0.25 by default), each a linked
   list, scanned in increasing order; a pixel is frozen when popped. A binary
   heap with duplicate entries took 63 ms, no faster than scikit-fmm (80 ms);
   the bucket queue took 14 ms and makes the march O(N). Popping out of order
   within one bucket costs at most a bucket width in a value's *order*, and
   since values are exact distances to carried seeds the effect on accuracy is
   far below the target.

Measured with both in place (``silpose bench --suite kernels``, same run, same
2 cores, 640x480 person mask): 18 ms against scikit-fmm's 137 ms (7.5x faster;
target 4x), scipy EDT 11 ms, OpenCV exact 3-4 ms; error against the exact
transform mean 1e-6 px, max 0.012 px (targets 0.30 and 1.0).

References
----------
.. [1] J. A. Sethian, "A fast marching level set method for monotonically
   advancing fronts", PNAS 93(4), 1996.
.. [2] L. Yatziv, A. Bartesaghi, G. Sapiro, "O(N) implementation of the fast
   marching algorithm", J. Comput. Phys. 212, 2006.
.. [3] A. Telea, J. J. van Wijk, "An augmented fast marching method for
   computing skeletons and centerlines", VisSym 2002.
.. [4] C. Sminchisescu, A. Telea, "Human pose estimation from silhouettes. A
   consistent approach using distance level sets", WSCG 2002, sec. 4.2 and 5.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import runtime
from .launch import lean
from .arrays import F32, I32, U8
from .checks import bool_mask

_F32_MAX = float(np.finfo(np.float32).max)
_DI = (-1, -1, -1, 0, 0, 1, 1, 1)
_DJ = (-1, 0, 1, -1, 1, -1, 0, 1)


@lean
@ti.kernel
def _march_kernel(value: F32[1],
                  base: F32[1],
                  oy: I32[1],
                  ox: I32[1],
                  nearest: I32[1],
                  frozen: U8[1],
                  seeds: I32[1],
                  head: I32[1],
                  pool: I32[1],
                  width: ti.i32, vmin: ti.f32, inv_bucket: ti.f32, stop: ti.f32):
    """Serial march on a padded, flattened image (border pixels frozen as sentinels).

    Each pixel carries its offset ``(oy, ox)`` to its seed and the seed's initial
    value ``base``; a frozen pixel offers neighbour ``q`` the exact value
    ``base + |offset + step|``. ``nearest`` gets the flat index of the seed in
    the unpadded image (-1 where unreached).
    """
    nb = head.shape[0]
    for b in range(nb):
        head[b] = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        n = 0
        for k in range(seeds.shape[0]):
            p = seeds[k]
            base[p], oy[p], ox[p], frozen[p] = value[p], 0, 0, ti.u8(0)
            b = ti.min(ti.cast((value[p] - vmin) * inv_bucket, ti.i32), nb - 1)
            pool[2 * n], pool[2 * n + 1], head[b] = p, head[b], n
            n += 1
        b = 0
        while b < nb:
            e = head[b]
            if e < 0:
                b += 1
            else:
                head[b] = pool[2 * e + 1]
                p = pool[2 * e]
                if frozen[p] == 0:
                    frozen[p] = ti.u8(1)
                    vb, y, x = base[p], oy[p], ox[p]
                    for k in ti.static(range(8)):
                        q = p + _DI[k] * width + _DJ[k]
                        if frozen[q] == 0:
                            yy, xx = y + _DI[k], x + _DJ[k]
                            c = vb + ti.sqrt(ti.cast(yy * yy + xx * xx, ti.f32))
                            if c < value[q] and c <= stop:
                                value[q], base[q], oy[q], ox[q] = c, vb, yy, xx
                                bb = ti.cast((c - vmin) * inv_bucket, ti.i32)
                                bb = ti.min(ti.max(bb, b), nb - 1)
                                pool[2 * n], pool[2 * n + 1], head[bb] = q, head[bb], n
                                n += 1
    for p in range(value.shape[0]):
        nearest[p] = -1
        if value[p] < ti.math.inf:
            nearest[p] = (p // width - 1 - oy[p]) * (width - 2) + (p % width - 1 - ox[p])


@lean
@ti.kernel
def _collapse_kernel(nearest: I32[2],
                     region: U8[2],
                     u: F32[1],
                     contour: I32[1],
                     perimeter: F32[1],
                     total: ti.f32,
                     out: F32[2]):
    H, W = nearest.shape[0], nearest.shape[1]
    for i, j in ti.ndrange(H, W):
        best = 0.0
        s = nearest[i, j]
        if region[i, j] and s >= 0 and contour[s] >= 0:
            for k in ti.static(range(4)):
                ni, nj = i + (0, 0, 1, -1)[k], j + (1, -1, 0, 0)[k]
                if 0 <= ni < H and 0 <= nj < W:
                    t = nearest[ni, nj]
                    if region[ni, nj] and t >= 0 and contour[t] >= 0:
                        d = total
                        if contour[t] == contour[s]:
                            du = ti.abs(u[s] - u[t])
                            d = ti.min(du, perimeter[contour[s]] - du)
                        best = ti.max(best, d)
        out[i, j] = best


@dataclass(frozen=True)
class March:
    """Result of :func:`march`.

    Attributes
    ----------
    distance : float32 (H, W)
        Arrival value ``min_s v(s) + |p - s|``; ``+inf`` where the front never
        arrived (no seeds, or beyond ``stop``).
    nearest : int32 (H, W)
        Flat index (``row * W + col``) of the seed each pixel's value came
        from; ``-1`` where ``distance`` is ``+inf``.
    """

    distance: np.ndarray
    nearest: np.ndarray

    def carry(self, field: np.ndarray, fill=0) -> np.ndarray:
        """``field`` (H, W), read at every pixel's nearest seed (``fill`` where unreached).

        This is how a label or boundary parameter defined on the seeds travels
        with the front (the ``U`` of the augmented FMM [3]_).
        """
        field = np.asarray(field)
        if field.shape != self.nearest.shape:
            raise ValueError(f"field has shape {field.shape}, expected {self.nearest.shape}")
        out = field.ravel()[np.maximum(self.nearest, 0)]
        out[self.nearest < 0] = fill
        return out


def collapse(front: March, u: np.ndarray, contour: np.ndarray, perimeters: np.ndarray,
             region: np.ndarray) -> np.ndarray:
    """Length of boundary collapsing between the fronts of 4-neighbours (AFMM [3]_), float32 (H, W).

    Parameters
    ----------
    front : March
        A march from boundary seeds.
    u : float array (H, W)
        Boundary parameter (arc length along its contour) at each seed.
    contour : int array (H, W)
        Contour id of each seed, ``-1`` where none.
    perimeters : float array (K,)
        Length of each contour.
    region : bool (H, W)
        Pixels to measure; neighbours outside it are ignored.

    Returns
    -------
    float32 (H, W)
        ``max_q min(|dU|, L - |dU|)`` over the 4-neighbours ``q`` in ``region``
        whose fronts come from the same contour (of length ``L``; the minimum
        takes the wrap-around of a closed contour into account), and
        ``sum(perimeters)`` where a neighbour's front comes from another
        contour. 0 outside ``region``.
    """
    region = bool_mask(region, "region")
    shape = front.nearest.shape
    if region.shape != shape or np.shape(u) != shape or np.shape(contour) != shape:
        raise ValueError(f"u, contour and region must have shape {shape}")
    perimeters = np.asarray(perimeters, np.float32)
    out = np.zeros(shape, np.float32)
    runtime.ensure()
    _collapse_kernel(front.nearest, np.ascontiguousarray(region).view(np.uint8),
                     np.ascontiguousarray(u, np.float32).ravel(),
                     np.ascontiguousarray(contour, np.int32).ravel(),
                     perimeters if perimeters.size else np.zeros(1, np.float32),
                     float(perimeters.sum()), out)
    return out


def march(seeds: np.ndarray, values: np.ndarray | float = 0.0, *, stop: float | None = None,
          inside: np.ndarray | None = None, bucket: float = 0.25) -> March:
    """Fast-march a front from ``seeds`` with initial ``values``: ``D(p) = min_s v(s) + |p - s|``.

    Parameters
    ----------
    seeds : bool (H, W)
        Pixels where the front starts.
    values : float array (H, W) or scalar, optional
        Initial value of each seed (read on seeds only; must be finite there).
        0 gives the distance to the seeds; ``-D_1`` on skeleton points gives the
        re-inflation of sec. 5 (the union of the disks of radius ``D_1``).
    stop : float, optional
        End the march once the front passes this value: pixels whose value
        would exceed it keep ``+inf`` (and ``nearest == -1``); seeds whose
        initial value exceeds it are ignored. Default: march everywhere.
    inside : bool (H, W), optional
        Pixels the front may enter (seeds always count); the others keep
        ``+inf``. Default: the whole image.
    bucket : float, optional
        Width of the bucket queue's buckets in pixels (module notes).

    Returns
    -------
    March
        ``distance`` (float32) and ``nearest`` (flat index of the seed, int32).

    Notes
    -----
    Solves the Eikonal equation ``|grad D| = 1`` (eq. 11) by fast marching with
    the nearest seed carried by the front; see the module notes for the update
    and the queue. No seeds: ``+inf`` everywhere.
    """
    seeds = bool_mask(seeds, "seeds")
    values = np.asarray(values, dtype=np.float32)
    if values.ndim and values.shape != seeds.shape:
        raise ValueError(f"values has shape {values.shape}, expected {seeds.shape} or a scalar")
    if not np.isfinite(values if values.ndim == 0 else values[seeds]).all():
        raise ValueError("values must be finite on the seeds")
    if inside is not None and bool_mask(inside, "inside").shape != seeds.shape:
        raise ValueError(f"inside has shape {inside.shape}, expected {seeds.shape}")
    if not bucket > 0:
        raise ValueError(f"bucket must be positive, got {bucket}")
    stop = _F32_MAX if stop is None else float(stop)
    if np.isnan(stop):
        raise ValueError("stop must not be NaN")
    H, W = seeds.shape
    live = seeds & (values <= stop)
    Hp, Wp = H + 2, W + 2
    value = np.full((Hp, Wp), np.inf, np.float32)
    value[1:-1, 1:-1] = np.where(live, values, np.float32(np.inf))
    start = np.flatnonzero(value < np.inf).astype(np.int32)
    if start.size == 0:
        return March(np.full((H, W), np.inf, np.float32), np.full((H, W), -1, np.int32))
    frozen = np.ones((Hp, Wp), np.uint8)  # the padding: sentinels the front never enters
    frozen[1:-1, 1:-1] = 0 if inside is None else ~inside  # seeds are unfrozen by the kernel
    vmin, vmax = float(value.flat[start].min()), float(value.flat[start].max())
    vmax = min(stop, vmax + float(np.hypot(H, W)) + 2.0)
    nb = int((vmax - vmin) / bucket) + 2
    pool = start.size + 8 * H * W  # each seed pushed once, each frozen pixel pushes <= 8
    value = value.ravel()
    nearest = np.empty(Hp * Wp, np.int32)
    runtime.ensure()
    _march_kernel(value, np.empty_like(value), np.empty(Hp * Wp, np.int32),
                  np.empty(Hp * Wp, np.int32), nearest, frozen.ravel(), start,
                  np.empty(nb, np.int32), np.empty(2 * pool, np.int32),
                  Wp, vmin, 1.0 / bucket, stop)
    distance = value.reshape(Hp, Wp)[1:-1, 1:-1]
    nearest = nearest.reshape(Hp, Wp)[1:-1, 1:-1]
    return March(np.ascontiguousarray(distance), np.ascontiguousarray(nearest))


def distance_transform(mask: np.ndarray, *, max_distance: float | None = None) -> np.ndarray:
    """Euclidean distance of every pixel to ``mask`` (0 on it), by fast marching.

    Parameters
    ----------
    mask : bool (H, W)
        The silhouette ``S_g``.
    max_distance : float, optional
        End the march early: pixels farther than this are ``+inf``.

    Returns
    -------
    float32 (H, W)
        ``D`` of eq. (10)-(11): 0 on the mask, the distance to the nearest mask
        pixel centre elsewhere; ``+inf`` everywhere for an empty mask.

    Notes
    -----
    Matches ``scipy.ndimage.distance_transform_edt(~mask)`` to a mean error of
    well under 0.3 px (module notes; ``tests/kernels/test_fmm.py``).

    Examples
    --------
    >>> import numpy as np
    >>> mask = np.zeros((3, 5), bool)
    >>> mask[1, 0] = True
    >>> distance_transform(mask)[1].round(2)
    array([0., 1., 2., 3., 4.], dtype=float32)
    """
    if max_distance is not None and not max_distance >= 0:
        raise ValueError(f"max_distance must be >= 0 (or None), got {max_distance}")
    return march(bool_mask(mask), 0.0, stop=max_distance).distance


def inward_distance(mask: np.ndarray, *, max_distance: float | None = None) -> np.ndarray:
    """Distance from every pixel inside ``mask`` to the nearest background pixel (0 outside).

    ``D_1`` of sec. 5, as ``scipy.ndimage.distance_transform_edt(mask)``; a
    full mask (no background) gives ``+inf`` everywhere. The front starts at
    the background pixels 4-adjacent to the mask (the nearest background pixel
    of any mask pixel is one of them) and enters only the mask.
    """
    d = march(border(~bool_mask(mask)), 0.0, stop=max_distance, inside=mask).distance
    d[~mask] = 0
    return d


def border(region: np.ndarray) -> np.ndarray:
    """Pixels of ``region`` with a 4-neighbour outside it (within the image), bool (H, W)."""
    out = np.zeros_like(bool_mask(region, "region"))
    for axis in (0, 1):
        step = np.diff(region, axis=axis)
        lo, hi = [slice(None)] * 2, [slice(None)] * 2
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        out[tuple(lo)] |= step
        out[tuple(hi)] |= step
    return out & region
