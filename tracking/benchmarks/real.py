"""Bench ``real``: tracking a pedestrian in real footage from a ``--roi`` alone.

The footage is OpenCV's sample ``vtest.avi`` (768×576, 10 fps, 795 frames:
several people walking and crossing in front of a raised, fixed camera), which
Debian's ``opencv-doc`` package installs under
``/usr/share/doc/opencv-doc/examples/data/``; the suite skips, saying so, when
it is not installed (``apt-get install opencv-doc``). Nothing is copied.

The run is judged independently of the tracker's code path: a median
background of every 16th frame of the whole video (numpy), a max-channel
difference above 30 grey levels opened and closed with OpenCV, and the chosen
person's blob followed frame to frame as the connected component that best
overlaps the previous one (dilated). The logged pose, rendered with the logged
camera, is compared with that blob: IoU per frame, and whether the model is on
the chosen person (its centre inside the blob's box) in every frame. fps is the
tracker's own per-frame time (:attr:`Summary.frame_ms`).
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
from pathlib import Path

import cv2
import numpy as np

from silpose.tracking.bench import Row, Skip, suite

#: Where Debian's opencv-doc puts the sample video.
VTEST = Path("/usr/share/doc/opencv-doc/examples/data/vtest.avi")
#: The chosen person: the box in the first frame, and the window tracked.
ROI, START, FRAMES = (250, 214, 40, 100), 0, 40


def footage() -> Path:
    """The installed sample video, or :class:`Skip` saying how to get it."""
    path = Path(os.environ.get("SILPOSE_VTEST", VTEST))
    if not path.is_file():
        raise Skip(f"{path} not installed (apt-get install opencv-doc)")
    return path


def reference(path: Path, roi, start: int, frames: int) -> list[np.ndarray]:
    """The chosen person's independent foreground mask in each tracked frame."""
    cap = cv2.VideoCapture(str(path))
    video = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        video.append(image)
    background = np.median(np.stack(video[::16]), axis=0).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    x, y, w, h = roi
    previous = np.zeros(background.shape[:2], np.uint8)
    previous[y:y + h, x:x + w] = 1
    out = []
    for image in video[start:start + frames]:
        changed = (cv2.absdiff(image, background).max(axis=2) > 30).astype(np.uint8)
        changed = cv2.morphologyEx(cv2.morphologyEx(changed, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
        n, labels = cv2.connectedComponents(changed)
        near = cv2.dilate(previous, np.ones((9, 9), np.uint8)).astype(bool)
        votes = np.bincount(labels[near], minlength=n)
        votes[0] = 0
        blob = labels == int(np.argmax(votes)) if votes.max() else np.zeros_like(near)
        out.append(blob)
        previous = blob.astype(np.uint8)
    return out


def judge(path: Path, log_path: Path, roi=ROI, start=START, frames=FRAMES) -> dict:
    """Per frame: IoU of the logged pose (rendered with the logged camera and body size) with
    the reference, whether the model is on the chosen person, and whether the reference blob
    holds others too (its area over 1.6 × the median of the first five: a merge)."""
    from mcap.reader import make_reader

    from silpose.engine import BodyModel, Camera, render_silhouette
    from silpose.engine.body_size import scaled_body
    from silpose.engine.metrics import iou
    from silpose.tracking.log import read_log

    truth = reference(path, roi, start, frames)
    with open(log_path, "rb") as fh:
        meta = next(json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/config"]))
    camera = Camera.from_dict(meta["camera"] if "camera" in meta else meta["cameras"][0])
    model = BodyModel.default()
    typical = float(np.median([b.sum() for b in truth[:5]]))
    ious, on, merged = [], [], []
    for rec, blob in zip(read_log(log_path), truth):
        fit = rec.fit
        if fit.get("body_size"):
            model = scaled_body(BodyModel.default(), fit["body_size"]["height_scale"],
                                fit["body_size"]["width_scale"])[0]
        merged.append(bool(blob.sum() > 1.6 * typical))
        if not fit["params"]:
            ious.append(0.0)
            on.append(False)
            continue
        mask = render_silhouette(model, np.asarray(fit["params"]), camera)
        ious.append(float(iou(mask, blob)))
        ys, xs = np.nonzero(mask)
        bx, by, bw, bh = cv2.boundingRect(blob.view(np.uint8))
        on.append(bool(xs.size) and bx <= xs.mean() <= bx + bw and by <= ys.mean() <= by + bh)
    return {"ious": ious, "on_person": on, "merged": merged}


def save_overlays(log_path: Path, folder: Path, indices, *, width: int = 480,
                  quality: int = 80) -> list[Path]:
    """The logged overlays of ``indices`` as small JPEGs ``real-<index>.jpg`` in ``folder``."""
    from silpose.tracking.log import read_log

    out = []
    for rec in read_log(log_path, images=True):
        image = getattr(rec, "overlay", None)
        if rec.index in indices and image is not None:
            small = cv2.resize(image, (width, round(image.shape[0] * width / image.shape[1])),
                               interpolation=cv2.INTER_AREA)
            file = Path(folder) / f"real-{rec.index:03d}.jpg"
            cv2.imwrite(str(file), small, [cv2.IMWRITE_JPEG_QUALITY, quality])
            out.append(file)
    return out


def real_run_options() -> dict:
    """The settings of the real-footage run.

    A coarser mesh for a person about 90 px tall; fit budgets and thresholds for real
    silhouettes, noisier than the demo's (the default ``retry_iou`` of 0.88 would
    restart nearly every frame); a looser pull towards the prediction (60° per joint,
    0.15 m), as a pedestrian at 10 fps moves further between frames than the demo's
    walker at 25 fps.
    """
    from silpose.engine import BodyModel
    from silpose.tracking.tracker import TrackerConfig

    return {"config": TrackerConfig(max_iterations=15, restarts=1, retry_iou=0.7, iou_threshold=0.55,
                                    reference_sigma_deg=60.0, reference_sigma_m=0.15),
            "model": BodyModel.default(rings=8, segments=12)}


@suite("real")
def bench_real(quick: bool) -> list[Row]:
    from silpose.tracking.run import track

    path = footage()
    frames = 10 if quick else FRAMES
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "real.mcap"
        summary = track(str(path), out, start=START, frames=frames, roi=ROI, progress=False,
                        image_every=10, **real_run_options())
        result = judge(path, out, frames=frames)
    ious, on, merged = result["ious"], result["on_person"], result["merged"]
    alone = [v for v, m in zip(ious, merged) if not m] or [0.0]
    tracked = summary.frame_ms[1:] or summary.frame_ms
    accuracy = {"mean_iou": round(statistics.mean(ious), 3), "min_iou": round(min(ious), 3),
                "mean_iou_alone": round(statistics.mean(alone), 3), "merged_frames": sum(merged),
                "on_person": f"{sum(on)}/{len(on)}", "fps": round(1e3 * len(tracked) / sum(tracked), 2),
                "fps_run": round(summary.fps, 3), "failures": summary.failures}
    return [Row("real", "vtest.avi frame (tracked)", "silpose", f"{frames} frames 768x576",
                median_ms=statistics.median(tracked), min_ms=min(tracked), max_ms=max(tracked),
                repeats=len(tracked), accuracy=accuracy,
                note=f"roi {ROI}; IoU against an own median background + the person's blob")]
