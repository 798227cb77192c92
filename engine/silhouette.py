"""Silhouette extraction: background subtraction, thresholding, the subject's component.

Sminchisescu & Telea (2002, sec. 2.2) start the pipeline by "subtracting the
scene background and thresholding the result to a bilevel image". Here that
is :func:`foreground` (a shadow-aware colour distance to a background image),
:func:`clean` (a tiny opening and closing) and :func:`select_subject` (the
connected component that is the person), composed by :func:`extract_silhouette`
for one frame and by :class:`SilhouetteExtractor` for a sequence, whose
background may also be learned from the sequence itself (a temporal median,
or OpenCV's MOG2 / KNN subtractors).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Iterable, Literal

import cv2
import numpy as np

from silpose.kernels.checks import bool_mask

from . import crop

BackgroundModel = Literal["median", "mog2", "knn"]


def foreground(frame: np.ndarray, background: np.ndarray, *, threshold: float = 30.0,
               shadow: bool = True, shadow_min: float = 0.5) -> np.ndarray:
    """Pixels of ``frame`` that differ from ``background``, cast shadows excluded.

    Parameters
    ----------
    frame, background : ndarray, uint8 (H, W, 3)
        Image and background of the same size (any channel order).
    threshold : float
        Colour distance, in 0–255 units, above which a pixel has changed.
    shadow : bool
        Whether to classify darker, same-chromaticity pixels as background.
    shadow_min : float
        Darkest shadow: the lowest brightness ratio a shadow may have
        (as OpenCV's MOG2 ``shadowThreshold``).

    Returns
    -------
    ndarray, bool (H, W)

    Notes
    -----
    A pixel ``I`` with background ``B`` has changed when ``|I − B| > threshold``.
    With ``shadow``, a changed pixel is nevertheless background when it is a
    darker copy of ``B``: its brightness ratio ``α = I·B / B·B`` (the scale that
    brings ``B`` closest to ``I``) lies in ``[shadow_min, 1]`` and its
    chromaticity distortion ``|I − αB|`` is at most ``threshold`` (Horprasert,
    Harwood & Davis 1999). A subject of the background's own chromaticity, only
    darker, is therefore taken for a shadow.

    Only the pixels whose L1 distance ``Σ|I_c − B_c|`` (``cv2.absdiff``)
    exceeds ``threshold`` are tested: the L1 distance bounds the Euclidean
    one from above, so no other pixel can have changed.

    References
    ----------
    C. Sminchisescu and A. Telea, WSCG 2002, section 2.2.
    T. Horprasert, D. Harwood and L. S. Davis, "A statistical approach for
    real-time robust background subtraction and shadow detection", ICCV
    Frame-Rate Workshop, 1999.
    """
    _check_image(frame, "frame")
    _check_image(background, "background")
    if frame.shape != background.shape:
        raise ValueError(f"frame {frame.shape} and background {background.shape} differ in shape")
    frame, background = np.ascontiguousarray(frame), np.ascontiguousarray(background)
    # the L1 sum saturates at 255, so a threshold of 255 or more compares with 254
    near = np.flatnonzero(_l1_distance(frame, background) > min(threshold, 254))
    i, b = (np.take(image.reshape(-1, 3), near, axis=0).astype(np.float32)
            for image in (frame, background))
    ii, bb, ib = (np.einsum("nc,nc->n", u, v) for u, v in ((i, i), (b, b), (i, b)))
    changed = ii - 2 * ib + bb > threshold ** 2                      # |I - B|^2
    if shadow:
        alpha = ib / np.maximum(bb, 1.0)
        distortion = ii - alpha * ib                                 # |I - alpha B|^2
        changed &= ~((alpha >= shadow_min) & (alpha <= 1.0) & (distortion <= threshold ** 2))
    out = np.zeros(frame.shape[:2], bool)
    out.ravel()[near[changed]] = True
    return out


def _l1_distance(frame: np.ndarray, background: np.ndarray) -> np.ndarray:
    """``Σ_c |I_c − B_c|`` per pixel, uint8 (H, W), saturated at 255."""
    return cv2.transform(cv2.absdiff(frame, background), np.ones((1, 3)))


def clean(mask: np.ndarray, radius: int = 1) -> np.ndarray:
    """Open then close ``mask`` with an elliptic kernel of ``radius`` pixels (0: unchanged).

    The opening removes specks of sensor noise, the closing fills pinholes.
    Both run on the mask's box grown by ``2 * radius``: the opening stays
    inside the mask, the closing within ``radius`` of it, and no pixel there
    sees past that margin.
    """
    mask = _check_mask(mask, "mask")
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    if radius == 0:
        return mask.copy()
    out = np.zeros_like(mask)
    box = crop.box(mask, 2 * radius, even=True)
    if box is None:
        return out
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    opened = cv2.morphologyEx(mask[box].view(np.uint8), cv2.MORPH_OPEN, kernel)
    out[box] = cv2.morphologyEx(opened, cv2.MORPH_CLOSE, kernel).view(bool)
    return out


@dataclass(frozen=True)
class Subject:
    """The connected component :func:`select_subject` chose, and why.

    ``bbox`` is ``(x, y, w, h)``, ``centroid`` ``(x, y)`` in pixels; ``overlap``
    the pixels it shares with the roi or prior (its area when neither was given);
    ``candidates`` how many components were at least ``min_area``.
    """

    label: int
    area: int
    bbox: tuple[int, int, int, int]
    centroid: tuple[float, float]
    overlap: int
    candidates: int
    reason: str


def select_subject(mask: np.ndarray, roi=None, prior=None, *,
                   min_area: int = 100) -> tuple[np.ndarray, Subject | None]:
    """Keep the one connected component of ``mask`` that is the subject.

    Parameters
    ----------
    mask : ndarray, bool (H, W)
    roi : (x, y, w, h), optional
        A rectangle the subject is in (e.g. the user's or the tracker's box).
    prior : ndarray, bool (H, W), optional
        A mask the subject should overlap (e.g. the model's predicted silhouette).
    min_area : int
        Components smaller than this, in pixels, are never chosen.

    Returns
    -------
    subject : ndarray, bool (H, W)
        That component alone, or all False when there is none.
    info : Subject or None
        Which component and why; None when no component qualified (nothing
        changed, everything smaller than ``min_area``, or nothing overlapping
        the roi / prior).

    Notes
    -----
    Components are 8-connected (``cv2.connectedComponentsWithStats``, run on
    the box around the mask's pixels, with the same labels as on the whole
    image: see :func:`~silpose.engine.crop.box`). The chosen one has the largest overlap with the roi
    or the prior, or with the whole image when neither is given, i.e. it is
    the largest; ties go to the larger component.
    """
    mask = _check_mask(mask, "mask")
    if roi is not None and prior is not None:
        raise ValueError("give roi or prior, not both")
    if roi is not None:
        roi = _check_roi(roi)
    if prior is not None:
        prior = _check_mask(prior, "prior")
        if prior.shape != mask.shape:
            raise ValueError(f"prior {prior.shape} and mask {mask.shape} differ in shape")
    out = np.zeros_like(mask)
    box = crop.box(mask, even=True)
    if box is None:
        return out, None
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask[box].view(np.uint8),
                                                                   connectivity=8)
    area = stats[:, cv2.CC_STAT_AREA]
    if roi is not None:
        overlap = np.bincount(labels[_within(box, *roi)].ravel(), minlength=n)
        reason = f"largest overlap with roi {roi}"
    elif prior is not None:
        overlap = np.bincount(labels[prior[box]], minlength=n)
        reason = "largest overlap with prior"
    else:
        overlap = area.copy()
        reason = "largest component"
    eligible = area >= min_area
    eligible[0] = False                                   # label 0 is the background
    candidates = np.flatnonzero(eligible & (overlap > 0))
    if not candidates.size:
        return out, None
    best = candidates[np.lexsort((area[candidates], overlap[candidates]))[-1]]
    out[box] = labels == best
    top, left = box[0].start, box[1].start
    x, y, width, height = (int(v) for v in stats[best, :4])
    info = Subject(int(best), int(area[best]), (x + left, y + top, width, height),
                   (_shifted(centroids[best, 0], area[best], left),
                    _shifted(centroids[best, 1], area[best], top)),
                   int(overlap[best]), int(eligible.sum()), reason)
    return out, info


def _within(box, x: int, y: int, w: int, h: int):
    """The image rectangle ``(x, y, w, h)`` as slices of the crop ``box``, clipped to it."""
    top, left = box[0].start, box[1].start
    return np.s_[max(y - top, 0):max(y + h - top, 0), max(x - left, 0):max(x + w - left, 0)]


def _shifted(centroid: float, area: int, offset: int) -> float:
    """A centroid coordinate found on a crop, moved by ``offset`` into the image.

    OpenCV's centroid is the exact integer sum of the coordinates divided by
    the area: ``round(centroid * area)`` gives that sum back (exactly, for
    sums below 2**52), and the shifted sum divided once rounds as OpenCV's
    centroid on the whole image does.
    """
    return (round(float(centroid) * int(area)) + offset * int(area)) / int(area)


def extract_silhouette(frame: np.ndarray, background: np.ndarray, *, threshold: float = 30.0,
                       shadow: bool = True, shadow_min: float = 0.5, morphology: int = 1,
                       roi=None, prior=None, select: str = "largest",
                       min_area: int = 100) -> np.ndarray:
    """The subject's bilevel silhouette in ``frame`` against a background image (paper sec. 2.2).

    :func:`foreground` (``threshold``, ``shadow``, ``shadow_min``), then
    :func:`clean` (``morphology`` is the kernel radius), then, with
    ``select="largest"``, :func:`select_subject` (``roi``, ``prior``,
    ``min_area``); ``select="all"`` keeps every component.

    Returns
    -------
    ndarray, bool (H, W)
        All False when no subject was found (an empty scene); call
        :func:`select_subject` on ``clean(foreground(...))`` to learn why.
    """
    if select not in ("largest", "all"):
        raise ValueError(f"select must be 'largest' or 'all', got {select!r}")
    if select == "all" and (roi is not None or prior is not None):
        raise ValueError("roi and prior choose one component; select='all' keeps every one")
    mask = clean(foreground(frame, background, threshold=threshold, shadow=shadow,
                            shadow_min=shadow_min), morphology)
    if select == "all":
        return mask
    return select_subject(mask, roi, prior, min_area=min_area)[0]


def median_background(frames: Iterable[np.ndarray], n: int = 25, stride: int = 1) -> np.ndarray:
    """Background as the per-pixel temporal median of ``n`` frames, every ``stride``-th.

    A subject that moves covers each pixel in fewer than half of the sampled
    frames, so the median recovers the scene behind it. Stops reading
    ``frames`` after the last sample. Returns uint8 (H, W, 3).
    """
    if n < 1 or stride < 1:
        raise ValueError(f"n and stride must be >= 1, got n={n}, stride={stride}")
    sample = list(itertools.islice(frames, 0, (n - 1) * stride + 1, stride))
    if not sample:
        raise ValueError("no frames to learn the background from")
    for k, f in enumerate(sample):
        _check_image(f, f"frame {k * stride}")
        if f.shape != sample[0].shape:
            raise ValueError(f"frame {k * stride} {f.shape} differs from frame 0 {sample[0].shape}")
    return np.rint(np.median(np.stack(sample), axis=0)).astype(np.uint8)


class SilhouetteExtractor:
    """Silhouettes of a sequence: ``extractor(frame) -> bool (H, W)``, with ``.last_info``.

    :meth:`reselect` chooses the subject of the last frame again (another roi
    or prior) from the same foreground.

    Parameters
    ----------
    background : ndarray uint8 (H, W, 3), optional
        A background image (``method="median"`` only); else call :meth:`learn`,
        or, for ``"mog2"`` / ``"knn"``, just feed frames.
    method : {"median", "mog2", "knn"}
        ``"median"``: a static background (given, or the temporal median from
        :meth:`learn`) compared by :func:`foreground`. ``"mog2"`` / ``"knn"``:
        OpenCV's adaptive subtractors, updated on every frame; the pixels they
        label shadow (127) count as background.
    threshold, shadow, shadow_min, morphology, roi, prior, min_area
        As in :func:`extract_silhouette` (``threshold`` applies to ``"median"``;
        ``shadow`` and ``shadow_min`` also set the subtractors' shadow detection).
        ``roi`` and ``prior`` are defaults that a call may override.
        ``.note`` says in words which background is in use (for a run's log).
    update_rate : float
        For ``"median"``: after each frame the background pixels (outside the
        frame's foreground grown by ``update_margin`` pixels) move this far
        towards the frame, ``B ← (1 − r) B + r I``, so slow changes of light
        are followed while the subject, never background, leaves no trace;
        0 keeps the background fixed.
    update_margin : int
        Pixels around the foreground left out of that update.
    learning_rate : float
        For the subtractors, per call (``learn`` always uses OpenCV's own):
        ``-1`` lets OpenCV choose, ``1 / min(2 * frames seen, history)``; early
        on that is fast enough to absorb a subject that overlaps itself from
        frame to frame into the background, so after :meth:`learn` on an
        empty scene a small rate (e.g. ``0.002``) or ``0`` (frozen) is safer.
    **options
        Passed to ``cv2.createBackgroundSubtractorMOG2`` (``history``,
        ``varThreshold``) or ``...KNN`` (``history``, ``dist2Threshold``).
    """

    def __init__(self, background: np.ndarray | None = None, method: BackgroundModel = "median",
                 *, threshold: float = 30.0, shadow: bool = True, shadow_min: float = 0.5,
                 morphology: int = 1, roi=None, prior=None, min_area: int = 100,
                 update_rate: float = 0.0, update_margin: int = 5,
                 learning_rate: float = -1.0, **options):
        if method not in ("median", "mog2", "knn"):
            raise ValueError(f"method must be 'median', 'mog2' or 'knn', got {method!r}")
        if method == "median" and options:
            raise ValueError(f"options {sorted(options)} apply to 'mog2' and 'knn' only")
        if method != "median" and background is not None:
            raise ValueError("a background image applies to method='median'; "
                             "'mog2' and 'knn' learn theirs from the frames")
        if not 0.0 <= update_rate <= 1.0:
            raise ValueError(f"update_rate must be in [0, 1], got {update_rate}")
        if method != "median" and update_rate:
            raise ValueError("update_rate applies to method='median'; the subtractors use learning_rate")
        if background is not None:
            _check_image(background, "background")
        self.method, self.background = method, background
        self.update_rate, self.update_margin = float(update_rate), int(update_margin)
        self._running = None                     # float32 background of the slow update
        #: what the background is, for the run's log (set by whoever gives or learns it)
        self.note = ("given" if background is not None else
                     "none yet" if method == "median" else f"OpenCV {method.upper()} subtractor")
        self.threshold, self.shadow, self.shadow_min = threshold, shadow, shadow_min
        self.morphology, self.roi, self.prior, self.min_area = morphology, roi, prior, min_area
        self.learning_rate = learning_rate
        self.last_info: Subject | None = None
        self._mask = None                        # the last frame's cleaned foreground
        self._shape = None if background is None else background.shape
        self._subtractor = None
        if method != "median":
            create = (cv2.createBackgroundSubtractorMOG2 if method == "mog2"
                      else cv2.createBackgroundSubtractorKNN)
            self._subtractor = create(detectShadows=shadow, **options)
            self._subtractor.setShadowThreshold(shadow_min)

    def learn(self, frames: Iterable[np.ndarray], n: int = 25, stride: int = 1):
        """Learn the background from ``n`` frames, every ``stride``-th; returns ``self``.

        ``"median"``: their temporal median (:func:`median_background`);
        ``"mog2"`` / ``"knn"``: the subtractor is updated with each.
        """
        if self._subtractor is None:
            self.background = median_background(frames, n, stride)
            self._shape = self.background.shape
            self._running = None
            self.note = f"temporal median of {n} frames, every {stride}th"
        else:
            for frame in itertools.islice(frames, 0, (n - 1) * stride + 1, stride):
                self._foreground(frame, -1.0)
        return self

    def __call__(self, frame: np.ndarray, *, roi=None, prior=None) -> np.ndarray:
        """The subject's silhouette in ``frame``; ``.last_info`` says which component (or None)."""
        self.segment(frame)
        return self.reselect(roi=roi, prior=prior)

    def segment(self, frame: np.ndarray) -> np.ndarray:
        """The cleaned foreground of ``frame``, every component (:attr:`foreground_mask`), the
        background model updated: what calling the extractor does before choosing the subject,
        for callers that choose it themselves."""
        changed = self._foreground(frame, self.learning_rate)
        self._mask = clean(changed, self.morphology)
        if self.update_rate and self._subtractor is None:
            self._update(frame, changed)
        return self._mask

    def describe(self) -> str:
        """One line on the background model and the shadow test, for a run's log."""
        shadows = (f"shadows (brightness ratio {self.shadow_min:g}..1, same chromaticity) as background"
                   if self.shadow else "no shadow test")
        update = f", updated at rate {self.update_rate:g} outside the foreground" if self.update_rate else ""
        return f"{self.note}{update}; {shadows}"

    def _update(self, frame: np.ndarray, changed: np.ndarray) -> None:
        """Blend ``frame`` into the background where nothing changed (``update_rate``)."""
        if self._running is None:
            self._running = self.background.astype(np.float32)
        size = 2 * self.update_margin + 1
        busy = cv2.dilate(changed.view(np.uint8), np.ones((size, size), np.uint8))
        cv2.accumulateWeighted(frame, self._running, self.update_rate, mask=(busy == 0).view(np.uint8))
        self.background = cv2.convertScaleAbs(self._running)   # rounded, saturated to uint8

    @property
    def foreground_mask(self) -> np.ndarray:
        """The last frame's cleaned foreground, every component (before the subject is chosen)."""
        if self._mask is None:
            raise ValueError("no frame yet: call the extractor on one first")
        return self._mask

    def reselect(self, *, roi=None, prior=None) -> np.ndarray:
        """The subject among the last frame's components, chosen again with this roi or prior.

        As calling the extractor on that frame again, without a second update
        of the background model: e.g. with no prior, when the prior found
        nobody. Sets ``.last_info`` likewise.
        """
        if self._mask is None:
            raise ValueError("no frame yet: call the extractor on one first")
        if roi is None and prior is None:
            roi, prior = self.roi, self.prior
        subject, self.last_info = select_subject(self._mask, roi, prior, min_area=self.min_area)
        return subject

    def _foreground(self, frame, learning_rate):
        if self._subtractor is None:
            if self.background is None:
                raise ValueError("no background: pass one or call learn() first")
            return foreground(frame, self.background, threshold=self.threshold,
                              shadow=self.shadow, shadow_min=self.shadow_min)
        _check_image(frame, "frame")
        if self._shape is not None and frame.shape != self._shape:
            raise ValueError(f"frame {frame.shape} differs from the earlier frames {self._shape}")
        self._shape = frame.shape
        return self._subtractor.apply(frame, learningRate=learning_rate) == 255


def _check_image(image, name: str) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name} must be an (H, W, 3) array, got "
                         f"{getattr(image, 'shape', type(image).__name__)}")
    if image.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8, got {image.dtype} {image.shape}")


def _check_mask(mask, name: str) -> np.ndarray:
    return np.ascontiguousarray(bool_mask(np.asarray(mask), name))


def _check_roi(roi) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi must be (x, y, w, h), got {roi!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"roi width and height must be positive, got {roi!r}")
    return max(x, 0), max(y, 0), w + min(x, 0), h + min(y, 0)


from .smoothing import smooth_silhouette  # noqa: E402,F401  (public name: silpose.engine.silhouette.smooth_silhouette)
