"""Bench ``real``: tracking a pedestrian in real footage from a ``--roi`` alone.

The footage is OpenCV's sample ``vtest.avi`` (768×576, 10 fps, 795 frames:
several people walking and crossing in front of a raised, fixed camera), which
Debian's ``opencv-doc`` package installs under
``/usr/share/doc/opencv-doc/examples/data/``; the suite skips, saying so, when
it is not installed (``apt-get install opencv-doc``). Nothing is copied.

Four people are tracked, 40 frames each (:data:`SUBJECTS`). The run is judged
independently of the tracker's code path (:func:`reference`, :func:`score`): a
median background of every 16th frame of the whole video (numpy), a max-channel
difference above 30 grey levels opened and closed with OpenCV, and the chosen
person's blob followed frame to frame as the connected component that best
overlaps the previous one (dilated), checked by its RGB histogram: a blob of one
person's size but someone else's colours in the person's place means the person
is hidden behind them (``unseen``), and they are found again by size, colours
and motion. The logged pose, rendered with the logged camera, is compared with
that blob where the person is seen: IoU per frame, and whether the model is on
the chosen person (its centre inside the blob's box); in every frame, whether it
is on someone else (over half its pixels on other blobs). fps is the tracker's
own per-frame time (:attr:`Summary.frame_ms`).
"""

from __future__ import annotations

import functools
import json
import os
import statistics
import tempfile
from dataclasses import dataclass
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
#: First frames of the hold-out subjects (:func:`hold_out_subjects`), every 120 frames between the
#: chosen four's.
HOLD_OUT_STARTS = (60, 180, 360, 480, 600, 720)


def footage() -> Path:
    """The installed sample video, or :class:`Skip` saying how to get it."""
    path = Path(os.environ.get("SILPOSE_VTEST", VTEST))
    if not path.is_file():
        raise Skip(f"{path} not installed (apt-get install opencv-doc)")
    return path


#: Bhattacharyya distance (OpenCV's, RGB histograms of 8³ bins) from the person's colours above which
#: a blob is someone else: the four subjects' own blobs stay at 0.33 or under, the man in black who
#: walks in front of subject 120 is at 0.50–0.77, and a blob of both at 0.36–0.42.
SOMEONE_ELSE = 0.45
#: A blob over this × the person's usual area holds others too (merged).
MERGED = 1.6


@dataclass
class Reference:
    """The judge's own view of the chosen person, per frame (:func:`reference`)."""

    masks: list        #: the person's blob (all False where unseen)
    states: list       #: "alone", "merged" (the blob holds others too) or "unseen"
    others: list       #: every other foreground blob, one mask


def _colours(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    hist = cv2.calcHist([image], [0, 1, 2], mask.view(np.uint8), [8, 8, 8], [0, 256] * 3)
    return cv2.normalize(hist, hist, 1, 0, cv2.NORM_L1)


@functools.lru_cache(maxsize=2)
def _background(path: str, mtime: float) -> np.ndarray:
    """The judge's background: the median of every 16th frame of the whole video (decoded once per
    file and version, shared by every subject judged in it)."""
    cap = cv2.VideoCapture(path)
    samples, k = [], 0
    while cap.grab():
        if k % 16 == 0:
            samples.append(cap.retrieve()[1])
        k += 1
    return np.median(np.stack(samples), axis=0).astype(np.uint8)


def _frames(path: Path, start: int, count: int):
    """Frames ``start`` to ``start + count`` of the video (those before are skipped undecoded),
    with the judge's background."""
    cap = cv2.VideoCapture(str(path))
    for _ in range(start):
        cap.grab()
    frames = []
    while len(frames) < count:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    return frames, _background(str(path), os.path.getmtime(path))


def _foreground(image: np.ndarray, background: np.ndarray) -> np.ndarray:
    """The judge's foreground: a max-channel difference over 30 grey levels, opened and closed."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    changed = (cv2.absdiff(image, background).max(axis=2) > 30).astype(np.uint8)
    return cv2.morphologyEx(cv2.morphologyEx(changed, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)


def hold_out_subjects(path: Path, starts=HOLD_OUT_STARTS) -> list[tuple]:
    """``(roi, start)`` of a person chosen by a fixed rule at each of ``starts``, for subjects no one
    here picked or tuned on: the biggest blob of the judge's foreground of 800–4,000 px that is at
    least 1.8 times as tall as wide and 10 px clear of the image's edges (starts without one are
    left out). The rule can pick two people in one blob; it is what a user's box might be too."""
    out = []
    for start in starts:
        first, background = _frames(path, start, 1)
        if not first:
            continue
        n, _, stats, _ = cv2.connectedComponentsWithStats(_foreground(first[0], background))
        h, w = background.shape[:2]
        shaped = [i for i in range(1, n) if 800 <= stats[i, 4] <= 4000 and stats[i, 3] >= 1.8 * stats[i, 2]
                  and stats[i, 0] > 10 and stats[i, 1] > 10 and stats[i, 0] + stats[i, 2] < w - 10
                  and stats[i, 1] + stats[i, 3] < h - 10]
        if shaped:
            out.append((tuple(int(v) for v in stats[max(shaped, key=lambda i: stats[i, 4]), :4]), start))
    return out


def reference(path: Path, roi, start: int, frames: int) -> Reference:
    """The chosen person's independent foreground in each tracked frame.

    The foreground is a median background of every 16th frame of the whole video, a max-channel
    difference over 30 grey levels, opened and closed. The person is the blob in ``roi`` on the
    first frame, then the blob that best overlaps the last one (dilated). A blob over
    :data:`MERGED` × the person's usual area holds others too: it is the reference while it lasts
    (flagged ``merged``). One of a person's size there but of another's colours (its RGB histogram
    over :data:`SOMEONE_ELSE` from the mean of the first three frames') is someone in front of the
    person, who is hidden (``unseen``). When a merge splits (into pieces, or down to one person's
    size), the person is the piece of a person's size and colours nearest to where the last motion
    seen alone puts them (within their height and the motion since); with none, a merge that goes
    on in the biggest piece goes on. Once unseen, they are found again the same way among all blobs.
    """
    video, background = _frames(path, start, frames)
    x, y, w, h = roi
    previous = np.zeros(background.shape[:2], bool)
    previous[y:y + h, x:x + w] = True
    out = Reference([], [], [])
    colours, areas = [], []
    seen = velocity = None                 # (frame, centroid) last seen alone, and px per frame
    height = h
    for k, image in enumerate(video):
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(_foreground(image, background))
        model = np.mean(colours[:3], axis=0) if colours else None

        def distance(i):
            return 0.0 if model is None else cv2.compareHist(model, _colours(image, labels == i),
                                                              cv2.HISTCMP_BHATTACHARYYA)

        typical = float(np.median(areas[:5])) if areas else None
        best, pieces = 0, 0
        if previous.any():
            votes = np.bincount(labels[cv2.dilate(previous.view(np.uint8), np.ones((9, 9), np.uint8)) > 0],
                                minlength=n)
            votes[0] = 0
            best, pieces = (int(np.argmax(votes)) if votes.max() else 0), int(np.count_nonzero(votes))
            if best and typical and stats[best, 4] <= MERGED * typical and distance(best) > SOMEONE_ELSE:
                best = 0                   # one person, someone else, in the person's place: hidden behind them
        crowd = bool(best) and typical is not None and stats[best, 4] > MERGED * typical
        # the merge split: into a blob of one person's size, or into pieces (the others may still be one blob)
        split = out.states and out.states[-1] == "merged" and best and (not crowd or pieces > 1)
        if seen is not None and (not best or split):
            # the blob of a person's size and colours nearest to where they should be (out of a merge:
            # one of its pieces); else, if the merge goes on in the biggest piece, that piece; else unseen
            guess = seen[1] + velocity * (k - seen[0])
            reach = height + np.linalg.norm(velocity) * (k - seen[0])
            sized = [i for i in range(1, n) if 0.5 * typical <= stats[i, 4] <= MERGED * typical
                     and (not split or votes[i]) and np.linalg.norm(centroids[i] - guess) <= reach
                     and distance(i) <= SOMEONE_ELSE]
            best = min(sized, key=lambda i: np.linalg.norm(centroids[i] - guess)) if sized else best if crowd else 0
        blob = labels == best if best else np.zeros(labels.shape, bool)
        state = "unseen" if not best else "merged" if typical and blob.sum() > MERGED * typical else "alone"
        if state == "alone":
            centre = centroids[best]
            if seen is not None and k > seen[0]:
                velocity = (centre - seen[1]) / (k - seen[0])
            seen, height = (k, centre), stats[best, 3]
            velocity = np.zeros(2) if velocity is None else velocity
            areas.append(int(blob.sum()))
            colours.append(_colours(image, blob))
        out.masks.append(blob)
        out.states.append(state)
        out.others.append((labels > 0) & ~blob)
        previous = blob
    return out


def judge(path: Path, log_path: Path, roi=ROI, start=START, frames=FRAMES) -> dict:
    """:func:`score` of the logged poses, each rendered with the logged camera and body size,
    against :func:`reference`."""
    from mcap.reader import make_reader

    from silpose.engine import Camera, render_silhouette
    from silpose.tracking.log import read_log
    from silpose.tracking.log.export import with_bodies

    with open(log_path, "rb") as fh:
        meta = next(json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/config"]))
    camera = Camera.from_dict(meta["camera"] if "camera" in meta else meta["cameras"][0])
    masks = [render_silhouette(model, np.asarray(rec.fit["params"]), camera) if rec.fit["params"] else None
             for rec, model in with_bodies(read_log(log_path))]
    return score(masks, reference(path, roi, start, frames))


def score(masks: list, truth: Reference) -> dict:
    """Per frame: the reference's state; the IoU of the model's mask (None: no pose) with the
    person's blob and whether the model is on the person (its centre inside the blob's box), both
    None where the person is unseen; and whether the model is on someone else (over half its
    pixels on other blobs).

    Examples
    --------
    >>> person, other = np.zeros((20, 20), bool), np.zeros((20, 20), bool)
    >>> person[2:10, 2:6], other[2:10, 12:16] = True, True
    >>> truth = Reference([person, np.zeros_like(person)], ["alone", "unseen"], [other, other])
    >>> score([person, other], truth)
    {'ious': [1.0, None], 'on_person': [True, None], 'states': ['alone', 'unseen'], 'on_someone_else': [False, True]}
    """
    from silpose.engine.metrics import iou

    ious, on, elsewhere = [], [], []
    for mask, blob, state, others in zip(masks, truth.masks, truth.states, truth.others):
        elsewhere.append(bool(mask is not None and mask.any() and (mask & others).sum() > 0.5 * mask.sum()))
        if state == "unseen":
            ious.append(None)
            on.append(None)
        elif mask is None or not mask.any():
            ious.append(0.0)
            on.append(False)
        else:
            ious.append(float(iou(mask, blob)))
            ys, xs = np.nonzero(mask)
            bx, by, bw, bh = cv2.boundingRect(blob.view(np.uint8))
            on.append(bool(bx <= xs.mean() <= bx + bw and by <= ys.mean() <= by + bh))
    return {"ious": ious, "on_person": on, "states": list(truth.states), "on_someone_else": elsewhere}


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
    groups = {"chosen": SUBJECTS[:1] if quick else SUBJECTS, "hold-out": [] if quick else hold_out_subjects(path)}
    rows = []
    for group, subjects in groups.items():
        everything = {"ious": [], "on": [], "alone": [], "ms": [], "else": []}
        for roi, start in subjects:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "real.mcap"
                summary = track(str(path), out, start=start, frames=frames, roi=roi, progress=False,
                                images=False)   # the CLI's defaults: what a user with a --roi gets
                result = judge(path, out, roi=roi, start=start, frames=frames)
            rows.append(_row(group, roi, start, frames, summary, result, everything))
        if subjects:
            ms = everything["ms"]
            rows.append(Row("real", f"vtest.avi, every {group} subject", "silpose", f"{len(ms)} tracked frames 768x576",
                            median_ms=statistics.median(ms), min_ms=min(ms), max_ms=max(ms), repeats=len(ms),
                            accuracy={"mean_iou": round(statistics.mean(everything["ious"]), 3),
                                      "mean_iou_alone": round(statistics.mean(everything["alone"]), 3),
                                      "on_person": f"{sum(everything['on'])}/{len(everything['on'])}",
                                      "on_someone_else": sum(everything["else"]),
                                      "fps": round(1e3 * len(ms) / sum(ms), 2)}))
    return rows


def _row(group: str, roi, start: int, frames: int, summary, result: dict, everything: dict) -> Row:
    """One subject's row of the suite; its figures are added to ``everything``."""
    seen = [s != "unseen" for s in result["states"]]
    ious = [v for v in result["ious"] if v is not None]
    on = [v for v in result["on_person"] if v is not None]
    alone = [v for v, s in zip(result["ious"], result["states"]) if s == "alone"]
    tracked = summary.frame_ms[1:] or summary.frame_ms
    for key, values in (("ious", ious), ("on", on), ("alone", alone), ("ms", tracked),
                        ("else", result["on_someone_else"])):
        everything[key] += values
    accuracy = {"mean_iou": round(statistics.mean(ious), 3), "min_iou": round(min(ious), 3),
                "mean_iou_alone": round(statistics.mean(alone), 3) if alone else None,
                "merged_frames": result["states"].count("merged"), "unseen_frames": seen.count(False),
                "on_person": f"{sum(on)}/{len(on)}", "on_someone_else": sum(result["on_someone_else"]),
                "fps": round(1e3 * len(tracked) / sum(tracked), 2), "fps_run": round(summary.fps, 3),
                "failures": summary.failures}
    return Row("real", f"vtest.avi from frame {start} ({group})", "silpose", f"{frames} frames 768x576",
               median_ms=statistics.median(tracked), min_ms=min(tracked), max_ms=max(tracked),
               repeats=len(tracked), accuracy=accuracy,
               note=f"roi {roi}; IoU where the person is seen, against an own median background + the person's blob")
