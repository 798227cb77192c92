"""Skeleton-based silhouette smoothing (Sminchisescu & Telea 2002, sec. 5, figs. 5-6).

Four steps, each a fast march or a vectorised numpy pass:

1. march inward from the background: the distance ``D_1`` of every silhouette
   pixel to the background, carrying the boundary parameter ``U`` (arc length
   along each boundary contour) of the augmented fast marching method;
2. the skeleton is where the front collapses onto itself: where 4-neighbours'
   fronts come from boundary points far apart along the boundary. The
   *importance* of a pixel is the length of boundary collapsing there;
3. prune: keep the skeleton points whose importance exceeds a threshold;
4. re-inflate: march outward from the pruned skeleton starting at ``-D_1`` and
   stop at 0, i.e. the union of the maximal disks of the kept points.

References
----------
.. [1] C. Sminchisescu, A. Telea, "Human pose estimation from silhouettes. A
   consistent approach using distance level sets", WSCG 2002, sec. 5.
.. [2] A. Telea, J. J. van Wijk, "An augmented fast marching method for
   computing skeletons and centerlines", VisSym 2002.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from silpose.kernels import collapse, march
from silpose.kernels.checks import bool_mask

from .crop import box as mask_box

#: Importance (px of boundary) above which a pixel counts as a skeleton point at
#: all: 4-neighbours whose fronts start at neighbouring boundary pixels differ by
#: at most one 8-connected step (sqrt 2) in ``U``.
SKELETON_MIN = 2.0

#: Automatic threshold: ``AUTO_FACTOR * sqrt(silhouette area)`` px of boundary
#: (see :func:`auto_threshold`).
AUTO_FACTOR = 0.12


@dataclass(frozen=True)
class SmoothingResult:
    """Every stage of :func:`skeleton_smoothing` (all (H, W) like the input mask).

    Attributes
    ----------
    mask : bool
        The silhouette smoothed: the raw one with the holes and blobs whose
        contour is at most twice the threshold filled and erased.
    distance : float32
        ``D_1``: distance of each silhouette pixel to the background, 0 outside.
    importance : float32
        Length of boundary (px) collapsing at each pixel, 0 outside; pixels whose
        fronts come from different contours get the total boundary length.
    skeleton : bool
        ``importance > SKELETON_MIN``.
    pruned : bool
        Skeleton points with ``importance > threshold``.
    smoothed : bool
        Union of the disks of radius ``D_1`` centred on the pruned skeleton.
    threshold : float
        The pruning threshold used, px of boundary length.
    """

    mask: np.ndarray
    distance: np.ndarray
    importance: np.ndarray
    skeleton: np.ndarray
    pruned: np.ndarray
    smoothed: np.ndarray
    threshold: float


def auto_threshold(mask: np.ndarray) -> float:
    """Pruning threshold chosen from the shape: ``AUTO_FACTOR * sqrt(area)`` px of boundary.

    The paper sets the threshold by trial and error and names an adaptive one as
    future work. Pruning at ``T`` removes every branch fed by less than ``T`` px
    of boundary: boundary jags and spurs (a few px) go first, a limb of
    half-width ``r`` only shortens once ``T > pi r``. Both scale with the size of
    the silhouette, for which ``sqrt(area)`` is a measure that, unlike the
    perimeter, noise on the boundary hardly changes. The factor 0.12 is the
    best of the noisy-person study in ``silpose bench --suite smooth`` and lands
    within 0.005 IoU of the best threshold on ``skimage.data.horse()`` as well.
    """
    return float(AUTO_FACTOR * np.sqrt(np.count_nonzero(bool_mask(mask))))


def _contours(mask: np.ndarray):
    """Boundary contours of ``mask`` (uint8, padded), all points concatenated.

    Returns the contours (for drawing), each contour's parent (``-1`` for outer
    contours, else the contour the hole is in), and per point the flat pixel
    index, contour id and arc length ``U`` from the contour's start, and the
    perimeter of every contour.
    """
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    lengths = np.array([len(c) for c in contours], np.int64)
    pts = np.concatenate(contours)[:, 0, :].astype(np.int64)
    ids = np.repeat(np.arange(len(contours)), lengths)
    start = np.cumsum(lengths) - lengths
    nxt = np.arange(len(pts)) + 1
    nxt[start + lengths - 1] = start
    steps = np.hypot(*(pts[nxt] - pts).T)
    before = np.cumsum(steps) - steps
    arc = before - before[start][ids]
    perimeters = np.add.reduceat(steps, start)
    flat = pts[:, 1] * mask.shape[1] + pts[:, 0]
    return contours, hierarchy[0, :, 3], flat, ids, arc, perimeters


def _boundary_parameter(inside: np.ndarray, flat, ids, arc):
    """``U`` and contour id on the background pixels 4-adjacent to the silhouette (flat).

    Contours run through silhouette pixels; the fronts of the inward march start
    at background pixels, so each of those takes the parameter of a 4-adjacent
    contour pixel (``-1`` for the id elsewhere).
    """
    W = inside.shape[1]
    u = np.zeros(inside.size, np.float64)
    c = np.full(inside.size, -1, np.int64)
    for offset in (1, -1, W, -W):
        n = flat + offset
        out = ~inside.ravel()[n]
        u[n[out]], c[n[out]] = arc[out], ids[out]
    return u, c


def _drop_insignificant(mask: np.ndarray, threshold: float) -> np.ndarray:
    """Fill the holes and erase the blobs whose contour is at most ``2 * threshold`` long.

    A blob with a single contour of length ``L`` has no skeleton point of
    importance above ``L / 2``, so pruning at ``threshold >= L / 2`` removes it
    whole: erasing it first changes nothing but the cost (speckle noise would
    otherwise spread the work over the whole frame). A hole is the
    complement's blob and is filled by the same rule. The contours are traced
    on the mask's box, padded with background.
    """
    kept = np.zeros_like(mask)
    box = mask_box(mask)
    if box is None:
        return kept
    padded = _padded(mask[box])
    contours, parents, _, _, _, perimeters = _contours(padded)
    small = perimeters <= 2 * threshold
    holes = parents >= 0
    big_hole_in = np.zeros(len(contours), bool)
    big_hole_in[parents[holes & ~small]] = True
    for select, colour in ((small & holes, 1), (small & ~holes & ~big_hole_in, 0)):
        cv2.drawContours(padded, [contours[k] for k in np.flatnonzero(select)], -1, colour,
                         thickness=cv2.FILLED)
    kept[box] = padded[1:-1, 1:-1].view(bool)
    return kept


def _padded(crop: np.ndarray) -> np.ndarray:
    """``crop`` (bool) as uint8 with a 1-px border of background."""
    return cv2.copyMakeBorder(crop.view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)


def _stages(crop: np.ndarray, threshold: float):
    """``D_1``, importance, skeleton, pruned skeleton and smoothed mask of ``crop`` (padded uint8)."""
    contours, parents, flat, ids, arc, perimeters = _contours(crop)
    inside = crop.astype(bool)
    u, c = _boundary_parameter(inside, flat, ids, arc)

    front = march((c >= 0).reshape(inside.shape), inside=inside)
    d1 = np.where(inside, front.distance, 0).astype(np.float32)
    imp = collapse(front, u.reshape(inside.shape), c.reshape(inside.shape), perimeters, inside)
    skeleton = imp > SKELETON_MIN
    pruned = skeleton & (imp > threshold)
    smoothed = march(pruned, -d1, stop=0.0).distance < 0
    return d1, imp, skeleton, pruned, smoothed


def _uncrop(crop: np.ndarray, box, shape) -> np.ndarray:
    """``crop`` (padded by 1 px) put back at ``box`` in a zero array of ``shape``."""
    out = np.zeros(shape, crop.dtype)
    out[box] = crop[1:-1, 1:-1]
    return out


def _checked(mask, threshold):
    """``mask`` checked (C-contiguous), and the threshold (:func:`auto_threshold` for ``None``)."""
    mask = np.ascontiguousarray(bool_mask(mask))
    if threshold is not None and not threshold >= 0:
        raise ValueError(f"threshold must be a non-negative number of pixels, got {threshold}")
    return mask, auto_threshold(mask) if threshold is None else threshold


def _smoothing(mask: np.ndarray, threshold: float):
    """The kept mask (:func:`_drop_insignificant`), its box and :func:`_stages` on it.

    Box and stages are None when nothing is kept.
    """
    kept = _drop_insignificant(mask, threshold)
    box = mask_box(kept)
    if box is None:
        return kept, None, None
    return kept, box, _stages(_padded(kept[box]), threshold)


def skeleton_smoothing(mask: np.ndarray, threshold: float | None = None) -> SmoothingResult:
    """Smooth a silhouette by pruning its skeleton and re-inflating it (sec. 5).

    Parameters
    ----------
    mask : bool (H, W)
        Raw silhouette. Pixels outside the image count as background, so a
        silhouette cut by the frame is rounded there too.
    threshold : float, optional
        Pruning threshold in px of boundary length: skeleton points fed by at
        most this much boundary are dropped, and so are holes whose contour is
        at most twice as long (a hole is the complement's blob, whose skeleton
        is fed by at most half its contour). ``None``: :func:`auto_threshold`.
        0 keeps the whole skeleton (the mask back, to within a pixel at the
        boundary).

    Returns
    -------
    SmoothingResult
        Every stage. Empty mask: all empty, ``D_1 = 0``, threshold 0 (or as
        given). Full mask: the frame is a rectangle, smoothed like any other.

    Notes
    -----
    ``D_1`` and the nearest boundary point of every pixel come from one inward
    fast march (:func:`silpose.kernels.march` from the background). The
    boundary parameter ``U`` is the arc length along each contour of
    ``cv2.findContours``; the importance of a pixel is
    ``max_q min(|dU|, L - |dU|)`` over its 4-neighbours ``q`` whose fronts come
    from the same contour of perimeter ``L`` (Telea & van Wijk 2002), and the
    total boundary length where they come from different contours (such points
    separate a hole from the outside, or two holes, and are kept). The
    re-inflation marches from the pruned skeleton with initial values ``-D_1``
    and stops at 0: ``{p : min_s |p - s| - D_1(s) < 0}``, a subset of the mask.
    Every stage runs on the box of the kept silhouette, padded by one pixel.
    """
    mask, threshold = _checked(mask, threshold)
    kept, box, stages = _smoothing(mask, threshold)
    if box is None:
        zero = np.zeros(mask.shape, np.float32)
        return SmoothingResult(kept, zero, zero, kept, kept, kept, float(threshold))
    return SmoothingResult(kept, *(_uncrop(a, box, mask.shape) for a in stages), float(threshold))


def smooth_silhouette(mask: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """The smoothed silhouette of :func:`skeleton_smoothing`, bool (H, W); only it is uncropped.

    Examples
    --------
    >>> from silpose.data import noisy, person_mask
    >>> from silpose.engine.metrics import iou
    >>> truth = person_mask(240, 320)
    >>> raw = noisy(truth, seed=0)
    >>> iou(smooth_silhouette(raw), truth) > iou(raw, truth)   # the noise is smoothed away
    True
    """
    mask, threshold = _checked(mask, threshold)
    kept, box, stages = _smoothing(mask, threshold)
    return kept if box is None else _uncrop(stages[-1], box, mask.shape)


def smoothing_panel(result: SmoothingResult, raw: np.ndarray | None = None) -> np.ndarray:
    """Figure 6 as one BGR uint8 image: raw, distance, skeleton by importance, pruned, smoothed.

    ``raw`` is the silhouette as given (default ``result.mask``, which has the
    small holes filled and small blobs erased); the smoothed tile outlines it in red.
    """
    raw = result.mask if raw is None else bool_mask(raw)

    def gray(m):
        return cv2.cvtColor(m.astype(np.uint8) * 255, cv2.COLOR_GRAY2BGR)

    def colour(values, where, top):
        scaled = np.clip(values / max(top, 1e-6), 0, 1)
        tile = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
        return np.where(where[..., None], tile, 0).astype(np.uint8)

    shape = result.mask.astype(np.uint8)[..., None] * np.uint8(60)
    imp = np.where(result.skeleton, result.importance, 0)
    top = np.percentile(imp[result.skeleton], 99) if result.skeleton.any() else 1.0
    skel = colour(imp, result.skeleton, top)
    skel = np.where(result.skeleton[..., None], skel, np.repeat(shape, 3, axis=2))
    pruned = np.where(result.pruned[..., None], np.uint8(255), np.repeat(shape, 3, axis=2))
    smooth = gray(result.smoothed)
    outline, _ = cv2.findContours(raw.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(smooth, outline, -1, (0, 0, 255), 1)
    d1 = result.distance
    tiles = [gray(raw), colour(d1, result.mask, d1.max(initial=0)), skel, pruned, smooth]
    names = ["raw", "distance D1", "skeleton (importance)",
             f"pruned (T={result.threshold:.1f} px)", "smoothed"]
    for tile, name in zip(tiles, names):
        cv2.putText(tile, name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 200, 255), 1,
                    cv2.LINE_AA)
    return np.hstack([np.ascontiguousarray(t) for t in tiles])
