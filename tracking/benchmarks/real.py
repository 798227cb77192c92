"""Bench ``real``: tracking a pedestrian in real footage from a ``--roi`` alone.

The footage is OpenCV's sample ``vtest.avi`` (768×576, 10 fps, 795 frames:
several people walking and crossing in front of a raised, fixed camera), which
Debian's ``opencv-doc`` package installs under
``/usr/share/doc/opencv-doc/examples/data/``; the suite skips, saying so, when
it is not installed (``apt-get install opencv-doc``). Nothing is copied.

Four people are tracked, 40 frames each (:data:`SUBJECTS`). The run is judged
independently of the tracker's code path: a median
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
#: The people tracked, each from a box in its first frame, 40 frames: (roi, first frame). The
#: first two walk towards each other and meet at the lamp post (frames 23-37 of the first, 9-11
#: of the second); the third passes behind the post; the fourth crosses others.
SUBJECTS = (((250, 214, 40, 100), 0), ((690, 217, 37, 87), 120), ((451, 250, 31, 104), 240),
            ((408, 242, 22, 79), 280))
ROI, START, FRAMES = SUBJECTS[0][0], SUBJECTS[0][1], 40


def footage() -> Path:
    """The installed sample video, or :class:`Skip` saying how to get it."""
    path = Path(os.environ.get("SILPOSE_VTEST", VTEST))
    if not path.is_file():
        raise Skip(f"{path} not installed (apt-get install opencv-doc)")
    return path


def reference(path: Path, roi, start: int, frames: int) -> tuple[list[np.ndarray], list[bool]]:
    """The chosen person's independent foreground mask in each tracked frame, and whether
    that blob holds others too (merged).

    The blob followed is the component that best overlaps the last one (dilated). A blob
    over 1.6 × the person's first area is a merge: it is the reference while it lasts
    (flagged), and when it splits the person is the piece of a person's size nearest to
    where the last motion seen alone puts them.
    """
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
    out, merged, areas = [], [], []
    seen = velocity = None                 # (frame, centroid) last seen alone, and px per frame
    for k, image in enumerate(video[start:start + frames]):
        changed = (cv2.absdiff(image, background).max(axis=2) > 30).astype(np.uint8)
        changed = cv2.morphologyEx(cv2.morphologyEx(changed, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(changed)
        near = cv2.dilate(previous, np.ones((9, 9), np.uint8)).astype(bool)
        votes = np.bincount(labels[near], minlength=n)
        votes[0] = 0
        best = int(np.argmax(votes)) if votes.max() else 0
        typical = float(np.median(areas[:5])) if areas else None
        if merged and merged[-1] and seen is not None and stats[best, 4] <= 1.6 * typical:
            # the merge split: the person-sized piece nearest to where the person should be
            guess = seen[1] + velocity * (k - seen[0])
            sized = [i for i in range(1, n) if 0.5 * typical <= stats[i, 4] <= 1.6 * typical]
            if sized:
                best = min(sized, key=lambda i: np.linalg.norm(centroids[i] - guess))
        blob = labels == best if best else np.zeros_like(near)
        is_merged = typical is not None and blob.sum() > 1.6 * typical
        if not is_merged and blob.any():
            centre = centroids[best]
            if seen is not None and k > seen[0]:
                velocity = (centre - seen[1]) / (k - seen[0])
            seen = (k, centre)
            velocity = np.zeros(2) if velocity is None else velocity
            areas.append(int(blob.sum()))
        out.append(blob)
        merged.append(bool(is_merged))
        previous = blob.astype(np.uint8)
    return out, merged


def judge(path: Path, log_path: Path, roi=ROI, start=START, frames=FRAMES) -> dict:
    """Per frame: IoU of the logged pose (rendered with the logged camera and body size) with
    the reference, whether the model is on the chosen person, and whether the reference blob
    holds others too (:func:`reference`)."""
    from mcap.reader import make_reader

    from silpose.engine import Camera, render_silhouette
    from silpose.engine.metrics import iou
    from silpose.tracking.log import read_log
    from silpose.tracking.log.export import with_bodies

    truth, merged_reference = reference(path, roi, start, frames)
    with open(log_path, "rb") as fh:
        meta = next(json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/config"]))
    camera = Camera.from_dict(meta["camera"] if "camera" in meta else meta["cameras"][0])
    ious, on, merged = [], [], list(merged_reference)
    for (rec, model), blob in zip(with_bodies(read_log(log_path)), truth):
        fit = rec.fit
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


@suite("real", opt_in=True)
def bench_real(quick: bool) -> list[Row]:
    from silpose.tracking.run import track

    try:
        path = footage()
    except Skip as exc:
        return [Row("real", "vtest.avi", "silpose", "-", note=f"skipped: {exc}")]
    frames = 10 if quick else FRAMES
    rows, everything = [], {"ious": [], "on": [], "alone": [], "ms": []}
    for roi, start in SUBJECTS[:1] if quick else SUBJECTS:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "real.mcap"
            summary = track(str(path), out, start=start, frames=frames, roi=roi, progress=False,
                            images=False)   # the CLI's defaults: what a user with a --roi gets
            result = judge(path, out, roi=roi, start=start, frames=frames)
        ious, on, merged = result["ious"], result["on_person"], result["merged"]
        alone = [v for v, m in zip(ious, merged) if not m]
        tracked = summary.frame_ms[1:] or summary.frame_ms
        for key, values in (("ious", ious), ("on", on), ("alone", alone), ("ms", tracked)):
            everything[key] += values
        accuracy = {"mean_iou": round(statistics.mean(ious), 3), "min_iou": round(min(ious), 3),
                    "mean_iou_alone": round(statistics.mean(alone), 3) if alone else None,
                    "merged_frames": sum(merged), "on_person": f"{sum(on)}/{len(on)}",
                    "fps": round(1e3 * len(tracked) / sum(tracked), 2), "fps_run": round(summary.fps, 3),
                    "failures": summary.failures}
        rows.append(Row("real", f"vtest.avi from frame {start} (tracked)", "silpose",
                        f"{frames} frames 768x576", median_ms=statistics.median(tracked),
                        min_ms=min(tracked), max_ms=max(tracked), repeats=len(tracked), accuracy=accuracy,
                        note=f"roi {roi}; IoU against an own median background + the person's blob"))
    ms = everything["ms"]
    rows.append(Row("real", "vtest.avi, every subject", "silpose", f"{len(ms)} tracked frames 768x576",
                    median_ms=statistics.median(ms), min_ms=min(ms), max_ms=max(ms), repeats=len(ms),
                    accuracy={"mean_iou": round(statistics.mean(everything["ious"]), 3),
                              "mean_iou_alone": round(statistics.mean(everything["alone"]), 3),
                              "on_person": f"{sum(everything['on'])}/{len(everything['on'])}",
                              "fps": round(1e3 * len(ms) / sum(ms), 2)}))
    return rows
