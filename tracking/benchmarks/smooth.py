"""Skeleton-based silhouette smoothing (sec. 5): speed beside scikit-image, and a quality study.

The study adds the noise of background subtraction (spurious pixels, holes, a
jagged boundary; :func:`shapes.noisy`) to a clean silhouette and scores the IoU
of the smoothed silhouette with the clean one, against the IoU of the raw noisy
one, over a range of thresholds; the automatic threshold is scored beside the
best of the range. Shapes: the person-like mask, and ``skimage.data.horse()``.
"""

import numpy as np

from silpose.engine.metrics import iou
from silpose.engine.smoothing import skeleton_smoothing
from silpose.tracking.bench import Row, Skip, compare, suite
from silpose.data import noisy, person_mask

THRESHOLDS = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 60.0, 80.0)


def _medial_axis(mask):
    from skimage.morphology import medial_axis

    return medial_axis(mask, return_distance=True)


@suite("smooth")
def smooth_speed(quick: bool):
    """Whole smoothing of a 640x480 person mask (clean and noisy) vs skimage medial_axis."""
    h, w = (120, 160) if quick else (480, 640)
    rows = []
    for label, mask in (("person", person_mask(h, w)), ("noisy person", noisy(person_mask(h, w)))):
        rows += compare("smooth", f"smooth {label}", f"{w}x{h}", {
            "silpose skeleton_smoothing": lambda: skeleton_smoothing(mask),
            "skimage medial_axis": lambda: _medial_axis(mask),
        }, repeats=3 if quick else 7, notes={
            "silpose skeleton_smoothing": "D1 + skeleton + importance + prune + re-inflate; target <= 10 ms",
            "skimage medial_axis": "skeleton and distance only (does less)"})
    return rows


def _study(name: str, clean: np.ndarray, seeds) -> list[Row]:
    size = f"{clean.shape[1]}x{clean.shape[0]}"
    raws = [noisy(clean, seed) for seed in seeds]
    raw_iou = np.mean([iou(r, clean) for r in raws])
    per_t = {t: np.mean([iou(skeleton_smoothing(r, t).smoothed, clean) for r in raws])
             for t in THRESHOLDS}
    autos = [skeleton_smoothing(r) for r in raws]
    auto_iou = np.mean([iou(a.smoothed, clean) for a in autos])
    best_t = max(per_t, key=per_t.get)
    rows = [Row("smooth", f"quality {name}", f"T={t:g}", size,
                accuracy={"iou_smoothed": round(float(v), 4), "iou_raw": round(float(raw_iou), 4)})
            for t, v in per_t.items()]
    rows.append(Row("smooth", f"quality {name}", "auto threshold", size, accuracy={
        "T_auto": round(float(np.mean([a.threshold for a in autos])), 2),
        "iou_auto": round(float(auto_iou), 4), "iou_best": round(float(per_t[best_t]), 4),
        "T_best": best_t, "iou_raw": round(float(raw_iou), 4)},
        note=f"{len(seeds)} noise draws"))
    return rows


@suite("smooth")
def smooth_quality_person(quick: bool):
    h, w = (240, 320) if quick else (480, 640)
    return _study("noisy person", person_mask(h, w), range(1 if quick else 5))


@suite("smooth")
def smooth_quality_horse(quick: bool):
    try:
        from skimage.data import horse
    except ImportError as exc:
        raise Skip("scikit-image not installed") from exc
    clean = ~horse()  # horse() is True on the background
    return _study("noisy horse", clean, range(1 if quick else 5))
