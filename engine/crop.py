"""A mask's work on its bounding box, not the whole frame (a person is a tenth of a frame or less).

:func:`box` gives the slices of the box around a bool mask's pixels; :func:`pixels` finds them
there. Every step that looks at one person's mask (cleaning, choosing the subject, smoothing,
its colours) runs on that box.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["box", "pixels"]


def box(mask: np.ndarray, margin: int = 0, *, even: bool = False):
    """Slices ``(rows, columns)`` of the box around ``mask``'s pixels grown by ``margin`` (clipped to
    the image), None when it has none.

    With ``even`` the box starts on an even row and column, so that OpenCV labels the components in
    it as in the whole image: in the raster order of the first 2×2 block of each (its block-based
    algorithms keep the image's block grid).

    Examples
    --------
    >>> mask = np.zeros((6, 8), bool); mask[3, 5] = mask[4, 2] = True
    >>> box(mask), box(mask, 1, even=True), box(np.zeros((2, 2), bool))
    ((slice(3, 5, None), slice(2, 6, None)), (slice(2, 6, None), slice(0, 7, None)), None)
    """
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask, dtype=bool).view(np.uint8))
    if w == 0:
        return None
    left, top = max(x - margin, 0), max(y - margin, 0)
    if even:
        left, top = left & ~1, top & ~1
    return np.s_[top:y + h + margin, left:x + w + margin]


def pixels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero(mask)`` of a 2-D mask, searched in its box only: the same pixels in the same order.

    Examples
    --------
    >>> mask = np.zeros((5, 6), bool); mask[1, 4] = mask[3, 2] = True
    >>> [a.tolist() for a in pixels(mask)]
    [[1, 3], [4, 2]]
    """
    where = box(mask)
    if where is None:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    ys, xs = np.nonzero(mask[where])
    return ys + where[0].start, xs + where[1].start
