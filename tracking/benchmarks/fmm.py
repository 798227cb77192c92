"""Fast marching distance transform (eq. 10-11) beside scikit-fmm, scipy and OpenCV."""

import cv2
import numpy as np

from silpose.kernels import distance_transform
from silpose.tracking.bench import Skip, compare, suite
from silpose.data import person_mask


def _skfmm(mask):
    try:
        import skfmm
    except ImportError as exc:
        raise Skip("scikit-fmm not installed") from exc
    # zero level set half-way between mask and background pixels
    return np.maximum(skfmm.distance(np.where(mask, -1.0, 1.0)), 0)


def _scipy(mask):
    try:
        from scipy.ndimage import distance_transform_edt
    except ImportError as exc:
        raise Skip("scipy not installed") from exc
    return distance_transform_edt(~mask)


def opencv_distance(mask):
    return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


@suite("kernels")
def fmm_distance(quick: bool):
    """Distance to a person-sized silhouette; accuracy against the exact transform."""
    h, w = (120, 160) if quick else (480, 640)
    mask = person_mask(h, w)
    impls = {
        "silpose fmm": lambda: distance_transform(mask),
        "scikit-fmm": lambda: _skfmm(mask),
        "scipy edt": lambda: _scipy(mask),
        "opencv exact": lambda: opencv_distance(mask),
    }
    exact = opencv_distance(mask)  # exact Euclidean transform (equal to scipy's to 2e-5 px)
    accuracy = {}
    for name, fn in impls.items():
        try:
            err = np.abs(np.asarray(fn(), np.float64) - exact)
        except Skip:
            continue
        accuracy[name] = {"mean_err_px": float(err.mean()), "max_err_px": float(err.max())}
    return compare("kernels", "fmm distance, person mask", f"{w}x{h}", impls,
                   repeats=3 if quick else 7, accuracy=accuracy,
                   notes={"scikit-fmm": "order 2, interface between pixels",
                          "opencv exact": "accuracy reference"})
