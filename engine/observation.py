"""What the likelihood terms sample on one view's silhouette, built once per frame (paper sec. 4.2).

An :class:`Observation` holds a camera's silhouette and, formed when first
asked and then shared by every evaluation of the frame, the fields the terms
read: the distance field D of eq. 10–11 (fast marching), the blurred
complement for Deutscher's term, the silhouette's pixels. A :class:`Field` is
one of them on a box of the image, sampled anywhere with its derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from silpose.kernels import distance_transform, sample_field

from .camera import Camera

__all__ = ["FIELD_MARGIN", "Field", "Observation"]

_BLUR_PX = 2.0

#: D is built on the silhouette's bounding box grown by this many pixels
#: (clipped to the image). It is exact there, since the box holds every
#: silhouette pixel; beyond it the sampler continues D as its value at the
#: box's edge plus the distance to the edge, an upper bound of the true D
#: that still pulls towards the silhouette, at a fifth of the full image's cost
#: (640 × 480, a person-sized silhouette; 64 px gave the same tracked demo at 1.5× the cost).
FIELD_MARGIN = 32


@dataclass(frozen=True)
class Field:
    """A field on a box of the image, ``values[y − y0, x − x0]``, that can be sampled anywhere."""

    values: np.ndarray
    origin: tuple[int, int] = (0, 0)   # (x0, y0) of the box

    def sample(self, points, *, hessian: bool = True, scratch: bool = False):
        """Value, gradient and Hessian at image points (:func:`~silpose.kernels.sample_field`);
        with ``scratch``, ``points`` (a float64 array) may be overwritten."""
        points = np.asarray(points, dtype=np.float64)
        if scratch:
            points -= self.origin
        else:
            points = points - self.origin
        return sample_field(self.values, points, hessian=hessian)


class Observation:
    """One view's silhouette and what the terms sample on it, computed once per frame.

    ``pixel_scale`` is the length, in pixels, of one unit of the distance terms
    (``attraction``, ``explanation``): their residuals are divided by it, so that
    their σ hold in the silhouette's own size rather than in pixels. At 1 (the
    default) σ is in pixels. A tracker passes the subject's height over the
    height that σ was set for, so that a person far from the camera (fewer
    pixels for the same error) is not held by the priors more than a near one.

    Examples
    --------
    >>> cam = Camera.look_at((0, 1, 5), (0, 1, 0), width=64, height=48)
    >>> mask = np.zeros((48, 64), bool); mask[10:40, 28:36] = True
    >>> obs = Observation(cam, mask, pixel_scale=0.5)
    >>> obs.area, obs.pixel_scale
    (240.0, 0.5)
    """

    def __init__(self, camera: Camera, silhouette, *, pixel_scale: float = 1.0):
        if not (np.isfinite(pixel_scale) and pixel_scale > 0):
            raise ValueError(f"pixel_scale must be a positive number, got {pixel_scale}")
        mask = np.asarray(silhouette)
        if mask.dtype != bool:
            raise ValueError(f"silhouette must be a bool mask, got dtype {mask.dtype}")
        if mask.shape != camera.shape:
            raise ValueError(f"silhouette is {mask.shape[1::-1] if mask.ndim == 2 else mask.shape} "
                             f"(W, H) but the camera is {camera.width}x{camera.height}")
        self.camera = camera
        self.silhouette = mask
        self.area = float(mask.sum())
        self.pixel_scale = float(pixel_scale)

    @cached_property
    def distance(self) -> Field:
        """D of eq. 10–11: 0 on the silhouette, the fast-marching distance to it elsewhere.

        Built on the silhouette's box grown by :data:`FIELD_MARGIN` pixels.
        """
        mask = self.silhouette
        rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
        if rows.size == 0:
            return Field(distance_transform(mask))   # +inf everywhere: sampling it raises
        (h, w), m = mask.shape, FIELD_MARGIN
        y0, y1 = max(rows[0] - m, 0), min(rows[-1] + m + 1, h)
        x0, x1 = max(cols[0] - m, 0), min(cols[-1] + m + 1, w)
        return Field(distance_transform(mask[y0:y1, x0:x1]), (int(x0), int(y0)))

    @cached_property
    def outside(self) -> Field:
        """1 − S̃: the silhouette's complement, blurred so that Deutscher's term has a gradient."""
        s = cv2.GaussianBlur(self.silhouette.astype(np.float32), (0, 0), _BLUR_PX)
        return Field(1.0 - s)

    @cached_property
    def pixels(self) -> np.ndarray:
        """(M, 2) x, y of the silhouette's pixels."""
        ys, xs = np.nonzero(self.silhouette)
        return np.stack([xs, ys], 1)
