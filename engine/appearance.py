"""The subject's appearance: a hue–saturation colour histogram and its distance.

A person's clothes keep their colours while the silhouette changes shape, so a
colour histogram of the pixels under the mask tells one person from another
through crossings and after a loss (Comaniciu, Ramesh & Meer 2003 track with
the same descriptor and distance). Hue and saturation are binned, brightness
is left out, so a shadowed limb or a brighter patch of floor light keeps the
same histogram; pixels too dark or too grey to have a reliable hue
(value or saturation below ``min_value`` / ``min_saturation``) fall into one
extra "achromatic" bin per brightness band.

The distance is the Bhattacharyya distance ``sqrt(1 − Σ sqrt(p q))`` of two
normalised histograms: 0 for the same colours, 1 for disjoint ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from . import crop

__all__ = ["Appearance", "bhattacharyya", "colour_bins", "colour_histogram"]

HUE_BINS, SAT_BINS, GREY_BANDS = 12, 4, 4


def colour_bins(image: np.ndarray, mask: np.ndarray, *, min_saturation: int = 40,
               min_value: int = 40) -> np.ndarray:
    """The histogram bin of every pixel of the BGR ``image`` under ``mask`` (int, in mask order).

    ``HUE_BINS × SAT_BINS`` chromatic bins, then ``GREY_BANDS`` achromatic bins by value.
    Only the mask's bounding box is converted (:func:`~silpose.engine.crop.box`).
    """
    mask = np.asarray(mask, bool)
    where = crop.box(mask)
    hsv = np.empty((0, 3), np.int32) if where is None else \
        cv2.cvtColor(np.ascontiguousarray(image[where]), cv2.COLOR_BGR2HSV)[mask[where]].astype(np.int32)
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    chromatic = (s >= min_saturation) & (v >= min_value)
    hue_bin = np.minimum(h * HUE_BINS // 180, HUE_BINS - 1)
    sat_bin = np.clip((s - min_saturation) * SAT_BINS // max(256 - min_saturation, 1), 0, SAT_BINS - 1)
    grey_bin = HUE_BINS * SAT_BINS + np.minimum(v * GREY_BANDS // 256, GREY_BANDS - 1)
    return np.where(chromatic, hue_bin * SAT_BINS + sat_bin, grey_bin)


def colour_histogram(image: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """Normalised colour histogram of the BGR ``image`` under ``mask``; None for an empty mask.

    The bins are :func:`colour_bins`'.

    Examples
    --------
    >>> img = np.zeros((4, 4, 3), np.uint8); img[:2] = (0, 0, 255)      # red top, black bottom
    >>> h = colour_histogram(img, np.ones((4, 4), bool))
    >>> round(float(h.sum()), 6), round(float(h.max()), 2)
    (1.0, 0.5)
    """
    if not np.any(mask):
        return None
    bins = colour_bins(image, mask)
    hist = np.bincount(bins, minlength=HUE_BINS * SAT_BINS + GREY_BANDS).astype(np.float64)
    return hist / hist.sum()


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya distance ``sqrt(1 − Σ sqrt(p q))`` of two normalised histograms, in [0, 1].

    Examples
    --------
    >>> p = np.array([0.5, 0.5, 0.0]); q = np.array([0.0, 0.0, 1.0])
    >>> bhattacharyya(p, p), bhattacharyya(p, q)
    (0.0, 1.0)
    """
    return float(np.sqrt(max(0.0, 1.0 - float(np.sum(np.sqrt(p * q))))))


@dataclass
class Appearance:
    """A running colour model of one subject: updated from its confirmed frames.

    ``rate`` is the weight of each new histogram (an exponential average), so
    the model follows slow changes of light but not a frame of another person.

    Examples
    --------
    >>> img = np.zeros((4, 4, 3), np.uint8); img[:] = (255, 0, 0)
    >>> model = Appearance(); model.update(img, np.ones((4, 4), bool))
    >>> model.distance(img, np.ones((4, 4), bool))
    0.0
    """

    rate: float = 0.1
    histogram: np.ndarray | None = None
    frames: int = 0

    def update(self, image: np.ndarray, mask: np.ndarray) -> None:
        """Blend the histogram under ``mask`` into the model (the first one sets it)."""
        hist = colour_histogram(image, mask)
        if hist is None:
            return
        old = hist if self.histogram is None else self.histogram
        self.histogram = (1 - self.rate) * old + self.rate * hist
        self.frames += 1

    def likely(self, image: np.ndarray, mask: np.ndarray, floor: float = 0.01) -> np.ndarray:
        """The pixels of ``mask`` whose colour bin holds at least ``floor`` of the model (bool (H, W)).

        Histogram back-projection (Swain & Ballard 1991): where a merged blob
        is the subject by colour. All of ``mask`` before the model has a histogram.
        """
        mask = np.asarray(mask, bool)
        if self.histogram is None:
            return mask.copy()
        out = np.zeros_like(mask)
        where = crop.box(mask)
        if where is not None:
            out[where][mask[where]] = self.histogram[colour_bins(image[where], mask[where])] >= floor
        return out

    def distance(self, image: np.ndarray, mask: np.ndarray) -> float:
        """Bhattacharyya distance of the pixels under ``mask`` to the model (1 when either is empty)."""
        hist = colour_histogram(image, mask)
        if hist is None or self.histogram is None:
            return 1.0
        return bhattacharyya(self.histogram, hist)
