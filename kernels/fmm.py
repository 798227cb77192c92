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
  FMM) travels with the front: :meth:`March.carry`.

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

_F32_MAX = float(np.finfo(np.float32).max)
_DI = (-1, -1, -1, 0, 0, 1, 1, 1)
_DJ = (-1, 0, 1, -1, 1, -1, 0, 1)


@ti.kernel
def _march_kernel(v0: ti.types.ndarray(dtype=ti.f32, ndim=2),
                  value: ti.types.ndarray(dtype=ti.f32, ndim=2),
                  nearest: ti.types.ndarray(dtype=ti.i32, ndim=2),
                  frozen: ti.types.ndarray(dtype=ti.u8, ndim=2),
                  head: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  nxt: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  item: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  vmin: ti.f32, inv_width: ti.f32, stop: ti.f32):
    H, W = value.shape[0], value.shape[1]
    nb = head.shape[0]
    for i, j in ti.ndrange(H, W):
        frozen[i, j] = ti.u8(0)
        value[i, j] = ti.math.inf
        nearest[i, j] = -1
        if v0[i, j] <= stop:
            value[i, j] = v0[i, j]
            nearest[i, j] = i * W + j
    for b in range(nb):
        head[b] = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        n = 0
        for i in range(H):
            for j in range(W):
                if nearest[i, j] >= 0:
                    b = ti.min(ti.cast((value[i, j] - vmin) * inv_width, ti.i32), nb - 1)
                    item[n] = i * W + j
                    nxt[n] = head[b]
                    head[b] = n
                    n += 1
        b = 0
        while b < nb:
            e = head[b]
            if e < 0:
                b += 1
            else:
                head[b] = nxt[e]
                p = item[e]
                i, j = p // W, p % W
                if frozen[i, j] == 0:
                    frozen[i, j] = ti.u8(1)
                    s = nearest[i, j]
                    si, sj = s // W, s % W
                    vs = v0[si, sj]
                    for k in ti.static(range(8)):
                        ni, nj = i + _DI[k], j + _DJ[k]
                        if 0 <= ni < H and 0 <= nj < W:
                            if frozen[ni, nj] == 0:
                                dy, dx = ni - si, nj - sj
                                c = vs + ti.sqrt(ti.cast(dy * dy + dx * dx, ti.f32))
                                if c < value[ni, nj] and c <= stop:
                                    value[ni, nj] = c
                                    nearest[ni, nj] = s
                                    bb = ti.cast((c - vmin) * inv_width, ti.i32)
                                    bb = ti.min(ti.max(bb, b), nb - 1)
                                    item[n] = ni * W + nj
                                    nxt[n] = head[bb]
                                    head[bb] = n
                                    n += 1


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


def _check_mask(mask, name: str = "mask") -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool numpy array, got "
                         f"{getattr(mask, 'dtype', type(mask).__name__)}")
    if mask.ndim != 2 or mask.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D (H, W) array, got shape {mask.shape}")
    return mask


def march(seeds: np.ndarray, values: np.ndarray | float = 0.0, *, stop: float | None = None,
          bucket: float = 0.25) -> March:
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
    seeds = _check_mask(seeds, "seeds")
    values = np.broadcast_to(np.asarray(values, dtype=np.float32), seeds.shape)
    if not np.isfinite(values[seeds]).all():
        raise ValueError("values must be finite on the seeds")
    if not bucket > 0:
        raise ValueError(f"bucket must be positive, got {bucket}")
    stop = _F32_MAX if stop is None else float(stop)
    if np.isnan(stop):
        raise ValueError("stop must not be NaN")
    H, W = seeds.shape
    distance = np.full((H, W), np.inf, np.float32)
    nearest = np.full((H, W), -1, np.int32)
    live = seeds & (values <= stop)
    if not live.any():
        return March(distance, nearest)
    v0 = np.where(live, values, np.float32(np.inf)).astype(np.float32)
    vmin = float(v0[live].min())
    vmax = min(stop, float(v0[live].max()) + float(np.hypot(H, W)) + 2.0)
    nb = int((vmax - vmin) / bucket) + 2
    pool = 9 * H * W  # each seed pushed once, each frozen pixel pushes <= 8 neighbours
    runtime.ensure()
    _march_kernel(v0, distance, nearest, np.empty((H, W), np.uint8),
                  np.empty(nb, np.int32), np.empty(pool, np.int32), np.empty(pool, np.int32),
                  vmin, 1.0 / bucket, stop)
    return March(distance, nearest)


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
    """
    return march(_check_mask(mask), 0.0, stop=max_distance).distance


def inward_distance(mask: np.ndarray, *, max_distance: float | None = None) -> np.ndarray:
    """Distance from every pixel inside ``mask`` to the nearest background pixel (0 outside).

    ``D_1`` of sec. 5, as ``scipy.ndimage.distance_transform_edt(mask)``; a
    full mask (no background) gives ``+inf`` everywhere.
    """
    return distance_transform(~_check_mask(mask), max_distance=max_distance)
