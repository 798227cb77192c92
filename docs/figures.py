"""Regenerate the README's pictures: ``python docs/figures.py`` (about a minute).

* ``docs/overlay.jpg``: demo frames tracked by ``silpose track``, the model's
  outline (yellow) and skeleton over the frame, the observed silhouette in magenta;
* ``docs/smoothing.png``: the skeleton smoothing panel of ``silpose smooth``
  on scikit-image's horse, with the noise of background subtraction;
* ``docs/metrics.png``: ``silpose log plot`` of the same run.
"""

from pathlib import Path

import cv2
import numpy as np
from skimage.data import horse

from silpose.engine.smoothing import skeleton_smoothing, smoothing_panel
from silpose.tracking import read_log
from silpose.data import noisy
from silpose.tracking.cli import main
from silpose.tracking.run import track

HERE = Path(__file__).parent


def overlay(run: Path, frames=(6, 24, 42, 58)) -> np.ndarray:
    shots = {f.index: f.overlay for f in read_log(run, images=["overlay"]) if f.index in frames}
    tiles = []
    for i in frames:
        image = shots[i]
        tiles.append(image[60:420, 120:520])
    return np.hstack(tiles)


if __name__ == "__main__":
    run = HERE / "demo.mcap"
    print(track(None, run, frames=60, progress=False))
    cv2.imwrite(str(HERE / "overlay.jpg"), overlay(run), [cv2.IMWRITE_JPEG_QUALITY, 88])
    main(["log", "plot", str(run), "-o", str(HERE / "metrics.png")])
    mask = noisy(~horse().astype(bool), seed=0)
    cv2.imwrite(str(HERE / "smoothing.png"), smoothing_panel(skeleton_smoothing(mask), mask))
    run.unlink()
