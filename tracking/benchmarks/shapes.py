"""Synthetic silhouettes for the benchmarks: a person-like mask and realistic noise."""

import cv2
import numpy as np


def person_mask(height: int = 480, width: int = 640) -> np.ndarray:
    """A person-like silhouette (torso ellipse, head disk, four limb capsules), bool (H, W).

    Drawn with OpenCV in a frame of the given size, scaled with the height, arms
    spread so that every limb is its own branch of the skeleton.
    """
    s = height / 480.0
    m = np.zeros((height, width), np.uint8)
    cx = width / 2.0

    def pt(x, y):
        return int(round(cx + x * s)), int(round(y * s))

    cv2.ellipse(m, pt(0, 220), (int(45 * s), int(80 * s)), 0, 0, 360, 1, -1)
    cv2.circle(m, pt(0, 110), int(28 * s), 1, -1)
    limbs = [((-35, 160), (-120, 255)), ((35, 160), (110, 75)),       # arms
             ((-22, 285), (-55, 445)), ((22, 285), (60, 445))]        # legs
    for a, b in limbs:
        cv2.line(m, pt(*a), pt(*b), 1, max(3, int(22 * s)), cv2.LINE_8)
    return m.astype(bool)


def noisy(mask: np.ndarray, seed: int = 0, *, speckle: float = 0.002, holes: int = 12,
          jag: float = 2.0) -> np.ndarray:
    """``mask`` with the noise of background subtraction, bool (H, W).

    Spurious foreground pixels and small blobs outside (``speckle`` of the
    pixels), small holes inside (``holes`` disks of 5 px), and a jagged
    boundary (the mask dilated or eroded by up to ``jag`` px along random runs
    of the contour).
    """
    rng = np.random.default_rng(seed)
    m = mask.copy()
    H, W = m.shape
    u8 = m.astype(np.uint8)
    grow = cv2.dilate(u8, np.ones((2 * int(jag) + 1,) * 2, np.uint8)).astype(bool)
    shrink = cv2.erode(u8, np.ones((2 * int(jag) + 1,) * 2, np.uint8)).astype(bool)
    # smooth random field along the boundary: +1 grows, -1 shrinks
    field = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), 3.0)
    field /= field.std() + 1e-12
    m = np.where(field > 0.8, grow, np.where(field < -0.8, shrink, m))
    m |= rng.random((H, W)) < speckle
    blobs = rng.random((H, W)) < speckle / 20
    m |= cv2.dilate(blobs.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    centres = np.zeros((H, W), np.uint8)
    centres.flat[rng.choice(np.flatnonzero(shrink), size=min(holes, int(shrink.sum())),
                            replace=False)] = 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    m &= ~cv2.dilate(centres, disk).astype(bool)
    return m
