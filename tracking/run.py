"""A tracking run: a source through a :class:`~silpose.tracking.tracker.Tracker` into a run log.

:func:`track` is three named pieces in a loop: :func:`open_run` (the source,
the camera, the background model and the tracker, all checked before the log
is touched), :func:`record_frame` (what one frame's step puts in the log) and
:class:`Tally` (the counts and errors that become the :class:`Summary`).
:func:`resolve_cameras` is the one place a run's cameras are chosen; the CLI
calls it too.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass, field
from functools import partial

import numpy as np

from silpose.engine import BodyModel, Camera, draw_overlay, render_silhouette
from silpose.engine.metrics import pose_errors
from silpose.engine.silhouette import SilhouetteExtractor
from silpose.errors import UserError

from .annotate import annotations, calibration, status_text
from .defaults import default_body, default_camera
from .outputs import check_outputs, inputs_of, paths_in
from .log import Ellipsoid, FrameRecord, Joint, RunLog, ViewRecord
from .sources import Frame
from .tracker import Step, Tracker, TrackerConfig
from .walker import self_calibrate, whole_source

__all__ = ["Run", "Summary", "Tally", "default_body", "default_camera", "open_run", "record_frame",
           "resolve_cameras", "scene", "track", "view_names"]

#: Frames of the source sampled for the background's temporal median.
BACKGROUND_SAMPLES = 25
#: Rate of the background's slow update outside the foreground (per frame).
BACKGROUND_UPDATE = 0.01


def resolve_cameras(source, cameras=None, **default) -> list[Camera]:
    """The cameras of a run, one per view: ``cameras`` (Cameras or camera JSON files) if
    given, else the source's own (``cameras``, or ``camera`` for one view), else
    :func:`default_camera`; each checked against its view's frame size.

    Raises
    ------
    UserError
        As many cameras as the source has views, or a camera whose image size is
        not its frames'.
    """
    views = len(getattr(source, "cameras", None) or [None])
    if cameras is None:
        cameras = getattr(source, "cameras", None) or [getattr(source, "camera", None)
                                                        or default_camera(*source.size, **default)]
    cameras = [c if isinstance(c, Camera) else Camera.load(c) for c in cameras]
    if len(cameras) != views:
        raise UserError(f"{len(cameras)} cameras for {views} views", param="camera")
    sizes = getattr(source, "sizes", None) or [tuple(source.size)] * views
    for v, (cam, size) in enumerate(zip(cameras, sizes)):
        if (cam.width, cam.height) != tuple(size):
            which = f"camera {v}" if views > 1 else "the camera"
            raise UserError(f"{which} is {cam.width}x{cam.height}, the frames {size[0]}x{size[1]}",
                            param="camera")
    return cameras


@dataclass
class Summary:
    """The outcome of :func:`track`; the accuracy fields only for a source with truth (the demo)."""

    output: str
    frames: int
    seconds: float
    mean_iou: float | None
    failures: int
    recoveries: int
    no_person: int
    starts: int
    joint_2d_px: float | None = None
    joint_3d_mm: float | None = None
    joint_angle_deg: float | None = None
    stage_ms: dict = field(default_factory=dict)
    #: wall-clock ms per frame, from the frame in hand to its record queued in the log
    #: (the stages plus building the record); the source's own time (decoding, or
    #: rendering the demo) is ``source_ms``
    frame_ms: list = field(default_factory=list)
    source_ms: list = field(default_factory=list)

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def __str__(self) -> str:
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        lines = [f"{self.output}: {self.frames} frames in {self.seconds:.1f} s ({self.fps:.2f} fps)",
                 f"mean IoU {fmt(self.mean_iou, '.3f')}, failures {self.failures}, recoveries "
                 f"{self.recoveries}, no person {self.no_person}, starts {self.starts}"]
        if self.joint_2d_px is not None:
            lines.append(f"against the truth: joints {self.joint_2d_px:.2f} px in the image, "
                         f"{self.joint_3d_mm:.0f} mm in 3D, joint angles {self.joint_angle_deg:.1f} deg")
        if self.stage_ms:
            lines.append("ms per frame: " + ", ".join(f"{k} {v:.0f}" for k, v in self.stage_ms.items()))
        return "\n".join(lines)


# ----------------------------------------------------------------------------- opening
@dataclass
class Run:
    """Everything a run needs before its first frame: made by :func:`open_run`."""

    source: object
    model: BodyModel
    cameras: list
    tracker: Tracker
    metadata: dict
    views: list = field(default_factory=list)  #: the views' names, in the order of ``cameras``

    @property
    def camera(self) -> Camera:
        """The first view's camera."""
        return self.cameras[0]

    @property
    def truth(self):
        """The source's true parameters by frame index (``None`` without ground truth)."""
        return getattr(self.source, "truth", None)


def _load_background(background, size, which: str = "background") -> np.ndarray:
    if isinstance(background, np.ndarray):
        image = background
    else:
        import cv2

        image = cv2.imread(os.fspath(background), cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"cannot read background image {background}", param="background")
    if (image.shape[1], image.shape[0]) != tuple(size):
        raise UserError(f"{which} is {image.shape[1]}x{image.shape[0]}, the frames {size[0]}x{size[1]}",
                        param="background")
    return image


def _given_backgrounds(background, source, views: int) -> list[np.ndarray]:
    """The views' backgrounds from ``background``: one image or image file, or a list of
    them matched to the views by order."""
    given = list(background) if isinstance(background, (list, tuple)) else [background]
    if len(given) != views:
        raise UserError(f"{len(given)} background image{'s' * (len(given) != 1)} for {views} "
                        f"view{'s' * (views != 1)}: one per view, in their order", param="background")
    sizes = getattr(source, "sizes", None) or [tuple(source.size)] * views
    names = view_names(source)
    return [_load_background(b, size, "background" if views == 1 else f"background of view {name!r}")
            for b, size, name in zip(given, sizes, names)]


def _length(source) -> int | None:
    """Frames in ``source``, or None when unknown (a video whose container does not say)."""
    try:
        return len(source)
    except TypeError:
        return None


def _extractors(source, background, config: TrackerConfig, views: int) -> tuple[list, str]:
    """Each view's background model: given, the source's own, or learned over the source;
    and a note of which."""
    if background is not None:
        return [SilhouetteExtractor(image, min_area=config.min_area)
                for image in _given_backgrounds(background, source, views)], "given"
    own = getattr(source, "backgrounds", None) or (
        [source.background] if getattr(source, "background", None) is not None else None)
    if own is not None:
        return [SilhouetteExtractor(np.asarray(b), min_area=config.min_area) for b in own], "the source's own"
    whole = whole_source(source)       # sampled over the whole video, not only the frames tracked
    total = _length(whole)
    stride = max(1, total // BACKGROUND_SAMPLES) if total else 5
    extractors = [SilhouetteExtractor(min_area=config.min_area, update_rate=BACKGROUND_UPDATE).learn(
        (f.images[v] for f in whole), BACKGROUND_SAMPLES, stride) for v in range(views)]
    where = "the whole source" if whole is not source else "the frames tracked"
    return extractors, f"{extractors[0].describe()}; sampled over {where}"


def _metadata(source, model: BodyModel, cameras: list, config: TrackerConfig, **run) -> dict:
    size = getattr(source, "size", None)
    return {
        "command": "track",
        "source": {"name": getattr(source, "name", type(source).__name__),
                   "fps": getattr(source, "fps", None), "size": list(size) if size else None},
        "run": run,
        "config": asdict(config),
        "camera": cameras[0].to_dict(),
        "views": [{"name": name, "camera": cam.to_dict()} for name, cam in zip(view_names(source), cameras)],
        "model": {"parts": [p.name for p in model.parts], "rings": model.rings, "segments": model.segments,
                  "params": len(model.param_names),
                  "estimated": [n for n, e in zip(model.param_names, model.estimated) if e]},
    }


def _check_roi(roi, size) -> None:
    """A box ``(x, y, w, h)`` of positive size that overlaps a ``size`` (width, height) frame."""
    if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
        raise UserError(f"roi must be x, y, w, h with w and h > 0, got {tuple(roi)}", param="roi")
    x, y, w, h = roi
    if x >= size[0] or y >= size[1] or x + w <= 0 or y + h <= 0:
        raise UserError(f"roi {tuple(roi)} lies outside the {size[0]}x{size[1]} frame", param="roi")


def open_run(source, *, frames: int | None = None, start: int = 0, init=None, camera=None, roi=None,
             background=None, config: TrackerConfig = TrackerConfig(),
             model: BodyModel | None = None) -> Run:
    """Open the source (a path, ``None`` for the demo, or an opened source), choose the
    camera, learn or load the background and build the tracker: every check a run makes
    before it writes anything. The arguments are :func:`track`'s."""
    from .sources import open_source

    if source is None or isinstance(source, (str, os.PathLike)):
        source = open_source(source, start=start, frames=frames)
    if roi is not None:
        _check_roi(roi, source.size)
        roi = tuple(int(v) for v in roi)
    model = model or default_body(roi, len(getattr(source, "cameras", None) or [None]))
    calibration = None
    if camera is None and getattr(source, "camera", None) is None and not getattr(source, "cameras", None):
        extractors, background_note = _extractors(source, background, config, 1)
        calibration = self_calibrate(source, extractors[0], roi, model)
        camera = None if calibration is None else calibration.camera
        cameras = resolve_cameras(source, None if camera is None else [camera])
    else:
        cameras = resolve_cameras(source, None if camera is None else
                                  list(camera) if isinstance(camera, (list, tuple)) else [camera])
        extractors, background_note = _extractors(source, background, config, len(cameras))
    if init is not None and not isinstance(init, np.ndarray):
        init = model.load_pose(init)
    tracker = Tracker(model, cameras, extractors, config=config, init=init, roi=roi)
    tracker.height_known = calibration is not None   # its scale came from the model's stature
    metadata = _metadata(source, model, cameras, config, start=start, frames=frames, roi=roi,
                         init="given" if init is not None else "automatic", background=background_note,
                         self_calibration=None if calibration is None else calibration.to_dict())
    return Run(source, model, cameras, tracker, metadata, view_names(source))


def view_names(source) -> list[str]:
    """The names of a source's views: its ``view_names``, else ``camera`` for a single view
    and ``view0``, ``view1``, ... for several."""
    names = getattr(source, "view_names", None)
    if names:
        return list(names)
    n = len(getattr(source, "cameras", None) or [None])
    return ["camera"] if n == 1 else [f"view{v}" for v in range(n)]


# ----------------------------------------------------------------------------- one frame's record
_SIDE_COLOURS = {"l": (0.3, 0.5, 0.9, 1.0), "r": (0.9, 0.4, 0.3, 1.0)}


def scene(model: BodyModel, params) -> tuple[list[Ellipsoid], list[Joint]]:
    """The body for the log's 3D channels: an ellipsoid per part (its world pose at the
    superquadric's centre, semi-axes a1 a2 a3) and a frame per joint."""
    kin = model.kinematics(params)
    shape = np.asarray(params)[model.shape_slice].reshape(-1, 9)
    parts, joints = [], []
    joint_of = {p.name: p.joint for p in model.parts}
    for i, p in enumerate(model.parts):
        pose = np.eye(4)
        pose[:3, :3] = kin.rotation[i]
        pose[:3, 3] = kin.origin[i]
        joints.append(Joint(p.joint, joint_of.get(p.parent), pose))
        centred = pose.copy()
        centred[:3, 3] += kin.rotation[i] @ np.asarray(p.center)
        parts.append(Ellipsoid(p.name, centred, tuple(shape[i, :3]),
                               _SIDE_COLOURS.get(p.name[:2].rstrip("_"), (0.8, 0.8, 0.8, 1.0))))
    return parts, joints


def _number(v) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def _subject_dict(subject) -> dict | None:
    return None if subject is None else {
        "reason": subject.reason, "bbox": list(subject.bbox), "area": subject.area,
        "overlap": subject.overlap, "candidates": subject.candidates}


def _fit_dict(step: Step, time_s: float, model: BodyModel, names: list[str]) -> dict:
    res = step.result
    subject = _subject_dict(step.subject)
    views = [{"name": name, "iou": _number(v_iou), "subject": _subject_dict(s)}
             for name, v_iou, s in zip(names, step.view_ious, step.subjects)]
    return {
        "index": step.index, "time_s": time_s,
        "param_names": model.param_names if res else [], "params": res.params.tolist() if res else [],
        "energy": _number(res.energy) if res else None,
        "terms": {k: _number(v) for k, v in res.terms.items()} if res else {},
        "iterations": res.iterations if res else 0, "lambda": _number(res.lam) if res else None,
        "status": step.status, "fit_status": res.status if res else None,
        "iou": _number(res.iou) if res else None, "mode": step.mode, "restarts": step.restarts,
        "subject": subject, "views": views, "timings_ms": dict(step.timings_ms),
        "identity": step.identities[0].to_dict() if step.identities else None,
        "body_size": step.body_size,
    }


def record_frame(run: Run, frame: Frame, step: Step, *, images: bool) -> tuple[FrameRecord, dict | None]:
    """One frame's log record (the images only if ``images``) and its errors against the
    truth (``None`` without truth or without a fit). ``/fit`` is filled in last, with the
    time this took as the ``log`` stage."""
    clock = time.perf_counter()
    rec = FrameRecord(frame.index, frame.time_s, {})
    res = step.result
    if res is not None:
        rec.parts, rec.joints = scene(run.model, step.params)
    names = run.views
    fitted = iter(res.masks if res is not None and res.masks else ())  # the model's, in the views seen
    text = status_text(frame.index, step.status, None if res is None else res.iou,
                       None if res is None else res.energy)
    for name, cam, image, silhouette, view_iou in zip(names, run.cameras, frame.images, step.silhouettes,
                                                      step.view_ious):
        view = ViewRecord(name, calibration=calibration(cam, frame_id=name))
        mask = next(fitted) if view_iou is not None else None
        if images:
            view.image, view.silhouette = image, silhouette
            if res is not None and mask is None:   # a view not fitted: its model mask rendered here (Taichi)
                mask = render_silhouette(run.model, step.params, cam)
            # drawn on the log's writer thread, while the tracker goes on (OpenCV and numpy only)
            if res is not None:
                view.overlay = partial(draw_overlay, image, run.model, step.params, cam, silhouette=silhouette,
                                       mask=mask)
            view.annotations = partial(annotations, run.model, step.params, cam, mask=mask,
                                       silhouette=silhouette, text=text)
        rec.views.append(view)
    errors = None
    if run.truth is not None:
        x_true, j_true = run.truth(frame.index), run.source.truth_joints(frame.index)
        rec.ground_truth = {"index": frame.index, "param_names": run.model.param_names,
                            "params": x_true.tolist(), "joint_names": run.model.joint_names,
                            "joints": j_true.tolist()}
        if step.result is not None:
            errors = rec.ground_truth["errors"] = pose_errors(run.model, step.params, run.camera,
                                                              x_true, j_true)
    step.timings_ms["log"] = 1e3 * (time.perf_counter() - clock)
    rec.fit = _fit_dict(step, frame.time_s, run.model, names)
    return rec, errors


# ----------------------------------------------------------------------------- the tally
@dataclass
class Tally:
    """Counts, IoUs, errors and times over a run's frames, for its :class:`Summary`."""

    counts: dict = field(default_factory=lambda: {"frames": 0, "failed": 0, "recovered": 0,
                                                  "no_person": 0, "start": 0})
    ious: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    stage_ms: dict = field(default_factory=dict)
    frame_ms: list = field(default_factory=list)
    source_ms: list = field(default_factory=list)

    def add(self, step: Step, errors: dict | None, *, frame_ms: float, source_ms: float) -> None:
        self.counts["frames"] += 1
        self.counts[step.status] = self.counts.get(step.status, 0) + 1
        self.counts["start"] += step.mode == "start"
        if step.result is not None and np.isfinite(step.result.iou):
            self.ious.append(step.result.iou)
        if errors is not None:
            self.errors.append(errors)
        for k, v in step.timings_ms.items():
            self.stage_ms[k] = self.stage_ms.get(k, 0.0) + v
        self.frame_ms.append(frame_ms)
        self.source_ms.append(source_ms)

    def summary(self, output, seconds: float) -> Summary:
        n = self.counts["frames"]
        mean = lambda key: float(np.mean([e[key] for e in self.errors])) if self.errors else None  # noqa: E731
        return Summary(
            output=os.fspath(output), frames=n, seconds=seconds,
            mean_iou=float(np.mean(self.ious)) if self.ious else None, failures=self.counts["failed"],
            recoveries=self.counts["recovered"], no_person=self.counts["no_person"],
            starts=self.counts["start"], joint_2d_px=mean("joint_2d_px"), joint_3d_mm=mean("joint_3d_mm"),
            joint_angle_deg=mean("joint_angle_deg"),
            stage_ms={k: v / n for k, v in self.stage_ms.items()} if n else {},
            frame_ms=self.frame_ms, source_ms=self.source_ms)


# ----------------------------------------------------------------------------- the loop
def track(source, output, *, frames: int | None = None, start: int = 0, init=None, camera=None,
          roi=None, background=None, images: bool = True, image_every: int = 1, progress: bool = True,
          config: TrackerConfig = TrackerConfig(), model: BodyModel | None = None,
          overwrite: bool = False, save_camera=None) -> Summary:
    """Track the person in ``source`` and write every frame to the run log ``output``.

    Parameters
    ----------
    source
        A video file, a folder of images, ``None`` (the built-in demo), or an
        opened source (:func:`~silpose.tracking.sources.open_source`).
    output
        The ``.mcap`` run log to write.
    frames, start
        Frames to track and the first one: applied when opening a path or
        ``None``; for an opened source only recorded in the log.
    init
        Start pose: a parameter vector or a pose JSON file (else automatic).
    camera
        A :class:`Camera` or camera JSON file, or a list of them, one per view
        of a multi-view source; default the source's own (the demo's) or
        :func:`default_camera` (:func:`resolve_cameras`).
    roi
        ``(x, y, w, h)`` of the subject in the first frame.
    background
        The empty scene: an image or image file, or a list of them, one per
        view of a multi-view source in the order of its views; default the
        source's own (the demo's), else the temporal median of 25 frames sampled
        over the whole video or folder, slowly updated outside the foreground,
        shadows suppressed.
    save_camera
        Write the run's camera (given, or self-calibrated from the walker over
        the first frames when none is given) to this camera JSON file.
    images, image_every
        Log the input, silhouette and overlay images (every k-th frame).
    progress
        Show a progress bar on stderr.
    overwrite
        Replace ``output`` if it exists (never an input: :func:`~.outputs.check_outputs`).

    Returns
    -------
    Summary

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C, after closing the log (every frame so far readable) and
        saying on stderr how many frames it holds.
    """
    from tqdm import tqdm

    run = open_run(source, frames=frames, start=start, init=init, camera=camera, roi=roi,
                   background=background, config=config, model=model)
    outputs = [output] + ([save_camera] if save_camera is not None else [])
    check_outputs(outputs, [*inputs_of(run.source), *paths_in(init, camera, background)],
                  overwrite=overwrite)  # RunLog then takes the output's lock before emptying it
    if save_camera is not None:
        run.camera.save(save_camera)
    tally = Tally()
    t0 = time.perf_counter()
    bar = tqdm(run.source, total=_length(run.source), unit="frame",
               desc="track", disable=not progress, file=sys.stderr, dynamic_ncols=True)
    try:
        with RunLog(output, metadata=run.metadata, images=images, image_every=image_every) as log:
            done = time.perf_counter()
            for frame in bar:
                got = time.perf_counter()
                step = run.tracker.step(frame.index, frame.images,
                                        None if frame.mask is None else [frame.mask])
                run.model = run.tracker.model          # the person's own size, once measured
                with_images = log.images and log.frames_written % log.image_every == 0
                rec, errors = record_frame(run, frame, step, images=with_images)
                log.write_frame(rec)
                done_before, done = done, time.perf_counter()
                tally.add(step, errors, frame_ms=1e3 * (done - got), source_ms=1e3 * (got - done_before))
                if step.result is not None:
                    bar.set_postfix(iou=f"{step.result.iou:.3f}", status=step.status, refresh=False)
    except KeyboardInterrupt:  # the log is closed by now, every frame so far readable
        print(f"interrupted: {tally.counts['frames']} frames in {output}", file=sys.stderr)
        raise
    finally:
        bar.close()
    return tally.summary(output, time.perf_counter() - t0)
