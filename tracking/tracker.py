"""Sequence tracking: the per-frame fit of the paper chained through time.

Sminchisescu & Telea (2002) fit one frame by local continuous search from "a
reasonable initialisation" (sec. 1, 3) and leave the wider search to temporal
processing. :class:`Tracker` supplies both around
:func:`silpose.engine.fit.fit_frame`, frame by frame:

1. *extract* the subject's silhouette by background subtraction (sec. 2.2):
   the component that best overlaps the predicted model's mask (on the first
   frame: the ``roi`` or the largest component);
2. *smooth* it through its pruned skeleton (sec. 5);
3. *predict* the pose at constant velocity in parameter space from the last
   good frames, clipped to the joint limits, and *fit* from there (the
   distance field of sec. 4.2 is built inside the fit, timed as ``distance``);
4. *detect failure*, an IoU of model and silhouette below
   ``iou_threshold`` or an energy far above the running median of the good
   frames, and *recover* by restarting from a few perturbed predictions and
   from the last good pose, in turn until one fits well (not failed, IoU at
   least ``retry_iou``); the best fit tried wins (``recovered`` when a
   restart won), and a frame that still fails is logged ``failed``. A weak
   but not failed fit (IoU below ``retry_iou``) tries the same restarts;
5. with no track yet (the first frame, after the person left, after
   ``reinit_after`` failures in a row) *start* automatically: an upright body
   stood where the silhouette's box meets the floor, fitted at several
   headings and leg/arm configurations, the best kept.

:func:`track` runs a whole source into a :class:`~silpose.tracking.log.RunLog`
and returns a :class:`Summary`.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from silpose.engine import BodyModel, Camera, draw_overlay, render_silhouette
from silpose.engine.fit import FitResult, fit_frame
from silpose.engine.likelihood import Observation
from silpose.engine.metrics import pose_errors
from silpose.engine.silhouette import SilhouetteExtractor, Subject, smooth_silhouette

from silpose.errors import UserError
from .log import Ellipsoid, FrameRecord, Joint, RunLog

__all__ = ["Step", "Summary", "Tracker", "TrackerConfig", "default_camera", "track"]

D = math.pi / 180


def default_camera(width: int, height: int, *, fov_y_deg: float = 55.0, eye=(0.0, 1.2, 5.0),
                   target=(0.0, 1.2, 0.0)) -> Camera:
    """The camera assumed for an uncalibrated video.

    By default 1.2 m above the floor (y = 0), looking horizontally along −z at
    a subject about 5 m away, 55° vertical field of view, principal point at
    the centre, square pixels.
    """
    return Camera.look_at(eye, target, width=width, height=height, fov_y_deg=fov_y_deg)


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of a :class:`Tracker` (logged with every run)."""

    terms: tuple = ("area", "attraction", "explanation")  #: likelihood terms (paper sec. 4 + ours)
    max_iterations: int = 30                #: per fit
    start_iterations: int = 8               #: per candidate of the automatic start
    start_refine: int = 3                   #: best candidates then fitted to the end
    smoothing: float | None = None          #: skeleton pruning threshold (None: automatic)
    min_area: int = 300                     #: px; a smaller subject counts as no person
    iou_threshold: float = 0.75             #: a fit below this IoU has failed
    retry_iou: float = 0.88                 #: below this IoU the restarts are tried too (the best fit wins)
    energy_jump: float = 4.0                #: ... as has one above this × the running median
    energy_window: int = 15                 #: good frames in the running median
    restarts: int = 3                       #: perturbed predictions tried on a failure (until one fits well)
    restart_sigma_deg: float = 10.0         #: their spread in the joint angles
    restart_sigma_m: float = 0.05           #: and in the root translation
    reinit_after: int = 3                   #: failures in a row before a fresh start
    start_headings_deg: tuple = tuple(range(-150, 181, 30))
    seed: int = 0                           #: of the restarts' perturbations
    velocity: float = 0.5                   #: damping of the constant-velocity prediction
    reference: bool = True                  #: pull each fit weakly towards its prediction
    reference_sigma_deg: float = 30.0       #: ... by this much per joint angle
    reference_sigma_root_deg: float = 3.0   #: ... and per root rotation (heading and tilt change slowly)
    reference_sigma_m: float = 0.05         #: ... and in the root translation
    rest_prior: bool = True                 #: broad anatomical prior (keeps hidden limbs plausible)


@dataclass
class Step:
    """What the tracker did with one frame."""

    index: int
    status: str                    # converged, max_iterations, ..., recovered, failed, no_person
    mode: str                      # "start" (automatic or given start), "track", or "none"
    silhouette: np.ndarray         # the smoothed mask fitted (empty for no_person)
    result: FitResult | None       # the fit kept (None for no_person)
    subject: Subject | None
    restarts: int = 0
    timings_ms: dict = field(default_factory=dict)

    @property
    def params(self) -> np.ndarray | None:
        return None if self.result is None else self.result.params


def _iou_key(res: FitResult) -> tuple:
    """Order fits by IoU with the silhouette, then by (lower) energy."""
    iou = res.iou if np.isfinite(res.iou) else -1.0
    return (round(float(iou), 3), -res.energy if np.isfinite(res.energy) else -np.inf)


class Tracker:
    """Tracks one person through a sequence, a :meth:`step` per frame.

    Parameters
    ----------
    model, camera
        The body model fitted (its ``estimated`` parameters) and the calibrated camera.
    extractor : SilhouetteExtractor
        With a background already (given or learned).
    config : TrackerConfig
    init : (P,) float, optional
        The pose to start from on the first frame (else the automatic start).
    roi : (x, y, w, h), optional
        Where the subject is in the first frame (else the largest component).
    """

    def __init__(self, model: BodyModel, camera: Camera, extractor: SilhouetteExtractor, *,
                 config: TrackerConfig = TrackerConfig(), init=None, roi=None):
        self.model, self.camera, self.extractor, self.config = model, camera, extractor, config
        self.init = None if init is None else model.check(init)
        self.roi = roi
        self.good: deque[tuple[int, np.ndarray]] = deque(maxlen=2)   # (index, params) of the last good fits
        self.energies: deque[float] = deque(maxlen=config.energy_window)
        self.failures_in_a_row = 0
        self._fitted = False
        self._rest = model.rest_pose()
        self._height = float(np.ptp(model.mesh(self._rest).vertices[:, 1]))
        sigma = np.full(len(model.param_names), config.reference_sigma_deg * D)
        sigma[:3] = config.reference_sigma_m
        sigma[3:6] = config.reference_sigma_root_deg * D
        self._reference_sigma = sigma

    # ------------------------------------------------------------------ one frame
    def step(self, index: int, image: np.ndarray) -> Step:
        """Extract, smooth, predict, fit, check and if needed recover or restart, for one frame."""
        timings = {}
        clock = time.perf_counter()

        def lap(stage):
            nonlocal clock
            now = time.perf_counter()
            timings[stage] = timings.get(stage, 0.0) + 1e3 * (now - clock)
            clock = now

        tracking = bool(self.good)
        prediction = self.predict(index) if tracking else None
        prior = render_silhouette(self.model, prediction, self.camera) if tracking else None
        lap("predict")
        roi = self.roi if not self._fitted else None        # the user's box picks the first subject
        raw = self.extractor(image, roi=roi, prior=prior)
        subject = self.extractor.last_info
        if subject is None and prior is not None:      # the person moved off the prediction
            raw = self.extractor.reselect()              # the same frame's foreground, no prior
            subject = self.extractor.last_info
        lap("extract")
        if subject is None or subject.area < self.config.min_area:
            self.lose()
            return Step(index, "no_person", "none", np.zeros_like(raw), None, subject, 0, timings)
        mask = smooth_silhouette(raw, self.config.smoothing)
        target = Observation(self.camera, mask)  # its distance field serves every fit of the frame
        lap("smooth")
        fits: list[FitResult] = []
        if tracking:
            mode = "track"
            first = self._fit(target, prediction, fits, reference=prediction)
            best, restarts = first, 0
            if self.weak(first):
                starts = self._perturbed(prediction, index)
                if len(self.good) > 1:  # with one good frame the prediction is that pose
                    starts.append(self.good[-1][1])
                for s in starts:                       # until one fits well; the best wins
                    res = self._fit(target, s, fits, reference=prediction)
                    best, restarts = max(best, res, key=_iou_key), restarts + 1
                    if not self.weak(best):
                        break
            recovered = best is not first
        else:
            mode = "start"
            best = self.start(target, fits)
            restarts, recovered = 0, False
        distance = sum(r.timings.get("fields_ms", 0.0) for r in fits)
        lap("fit")
        timings["fit"] -= distance
        timings["distance"] = distance
        self._fitted = True
        status = self._judge(index, best, recovered=recovered)
        return Step(index, status, mode, mask, best, subject, restarts, timings)

    def _judge(self, index: int, best: FitResult, *, recovered: bool) -> str:
        """The frame's status; a good fit joins the track, a failed one counts towards a restart."""
        if self.failed(best):
            self.failures_in_a_row += 1
            if self.failures_in_a_row >= self.config.reinit_after:
                self.lose()
            return "failed"
        self.failures_in_a_row = 0
        self.good.append((index, best.params))
        self.energies.append(best.energy)
        return "recovered" if recovered else best.status

    def lose(self) -> None:
        """Forget the track: the next frame with a person starts afresh."""
        self.good.clear()
        self.energies.clear()
        self.failures_in_a_row = 0

    # ------------------------------------------------------------------ pieces
    def predict(self, index: int) -> np.ndarray:
        """Constant velocity of the joint parameters from the last two good fits, within the limits.

        The velocity is damped by ``config.velocity`` (parameters the silhouette
        does not see would otherwise keep drifting); shape and proportions are
        carried over unchanged.
        """
        (i1, x1) = self.good[-1]
        if len(self.good) < 2:
            return x1.copy()
        (i0, x0) = self.good[0]
        x = x1.copy()
        j = self.model.joint_mask
        x[j] += self.config.velocity * (x1[j] - x0[j]) * (index - i1) / (i1 - i0)
        return np.clip(x, *self.model.limits)

    def failed(self, res: FitResult) -> bool:
        """IoU below the threshold, a non-finite energy, or a jump over the running median."""
        if not (np.isfinite(res.energy) and np.isfinite(res.iou)) or res.iou < self.config.iou_threshold:
            return True
        if len(self.energies) >= 3:
            return res.energy > self.config.energy_jump * max(statistics.median(self.energies), 1e-9)
        return False

    def weak(self, res: FitResult) -> bool:
        """Failed, or an IoU below ``retry_iou``: worth the restarts."""
        return self.failed(res) or res.iou < self.config.retry_iou

    def _fit(self, target: Observation, init, fits: list, iterations: int | None = None, *,
             reference=None) -> FitResult:
        init = np.clip(init, *self.model.limits)  # a previous fit may end a hair past a bound
        res = fit_frame(self.model, self.camera, target, init, terms=self.config.terms,
                        max_iterations=iterations or self.config.max_iterations,
                        reference=reference if self.config.reference else None,
                        reference_sigma=self._reference_sigma, rest=self.config.rest_prior)
        fits.append(res)
        return res

    def _perturbed(self, x: np.ndarray, index: int) -> list[np.ndarray]:
        """``restarts`` copies of ``x`` with Gaussian noise on the estimated joint parameters."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, index])
        sigma = np.where(np.arange(len(x)) < 3, cfg.restart_sigma_m, cfg.restart_sigma_deg * D)
        sigma = np.where(self.model.estimated, sigma, 0.0)
        lo, hi = self.model.limits
        return [np.clip(x + rng.normal(0.0, 1.0, x.shape) * sigma, lo, hi) for _ in range(cfg.restarts)]

    def start(self, target: Observation, fits: list) -> FitResult:
        """The first fit of a track: from ``init`` if given (once), else the automatic start."""
        if self.init is not None:
            init, self.init = self.init, None
            return self._fit(target, init, fits, reference=init)
        candidates = self.start_candidates(target.silhouette)
        quick = sorted((self._fit(target, x, fits, self.config.start_iterations) for x in candidates),
                       key=_iou_key, reverse=True)
        return max([self._fit(target, q.params, fits, reference=q.params)
                    for q in quick[: self.config.start_refine]], key=_iou_key)

    def start_candidates(self, mask: np.ndarray) -> list[np.ndarray]:
        """Upright poses stood on the floor below the silhouette, at several headings and strides.

        The box's bottom-centre pixel is back-projected onto the floor y = 0
        (the feet); when its ray does not reach the floor, the depth comes from
        the box height against the model's height. Each heading of
        ``start_headings_deg`` is tried standing, and in mid-stride with either
        leg forward (arms swinging opposite), its lowest point on the floor.
        """
        ys, xs = np.nonzero(mask)
        u, v = 0.5 * (xs.min() + xs.max()), float(ys.max())
        cam = self.camera
        ray = cam.R.T @ np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        depth = cam.fy * self._height / max(ys.max() - ys.min() + 1, 1)   # camera-frame z of the feet
        s = -cam.center[1] / ray[1] if ray[1] < 0 else depth
        feet = cam.center + s * ray
        base = self.model.pose(self._rest, root_tx=feet[0], root_tz=feet[2])
        strides = [{}]
        for lead, trail in (("l", "r"), ("r", "l")):
            strides.append({f"{lead}_hip_x": 20 * D, f"{trail}_hip_x": -15 * D, f"{trail}_knee": 20 * D,
                            f"{lead}_shoulder_x": -15 * D, f"{trail}_shoulder_x": 15 * D})
        lo, hi = self.model.limits
        out = []
        for h in self.config.start_headings_deg:
            for legs in strides:
                x = np.clip(self.model.pose(base, root_ry=h * D, **legs), lo, hi)
                x[self.model.index["root_ty"]] -= self.model.mesh(x).vertices[:, 1].min()  # feet down
                out.append(x)
        return out


# ----------------------------------------------------------------------------- the run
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


def _fit_dict(step: Step, time_s: float, model: BodyModel) -> dict:
    res = step.result
    subject = None if step.subject is None else {
        "reason": step.subject.reason, "bbox": list(step.subject.bbox), "area": step.subject.area,
        "overlap": step.subject.overlap, "candidates": step.subject.candidates}
    return {
        "index": step.index, "time_s": time_s,
        "param_names": model.param_names if res else [], "params": res.params.tolist() if res else [],
        "energy": _number(res.energy) if res else None,
        "terms": {k: _number(v) for k, v in res.terms.items()} if res else {},
        "iterations": res.iterations if res else 0, "lambda": _number(res.lam) if res else None,
        "status": step.status, "fit_status": res.status if res else None,
        "iou": _number(res.iou) if res else None, "mode": step.mode, "restarts": step.restarts,
        "subject": subject, "timings_ms": dict(step.timings_ms),
    }


def _metadata(source, model: BodyModel, camera: Camera, config: TrackerConfig, **run) -> dict:
    size = getattr(source, "size", None)
    return {
        "command": "track",
        "source": {"name": getattr(source, "name", type(source).__name__),
                   "fps": getattr(source, "fps", None), "size": list(size) if size else None},
        "run": run,
        "config": asdict(config),
        "camera": camera.to_dict(),
        "model": {"parts": [p.name for p in model.parts], "rings": model.rings, "segments": model.segments,
                  "params": len(model.param_names),
                  "estimated": [n for n, e in zip(model.param_names, model.estimated) if e]},
    }


def _load_background(background, size) -> np.ndarray:
    if isinstance(background, np.ndarray):
        image = background
    else:
        import cv2

        image = cv2.imread(os.fspath(background), cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"cannot read background image {background}")
    if (image.shape[1], image.shape[0]) != tuple(size):
        raise UserError(f"background is {image.shape[1]}x{image.shape[0]}, the frames {size[0]}x{size[1]}")
    return image


def _length(source) -> int | None:
    """Frames in ``source``, or None when unknown (a video whose container does not say)."""
    try:
        return len(source)
    except TypeError:
        return None


def track(source, output, *, frames: int | None = None, start: int = 0, init=None, camera=None,
          roi=None, background=None, images: bool = True, image_every: int = 1, progress: bool = True,
          config: TrackerConfig = TrackerConfig(), model: BodyModel | None = None) -> Summary:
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
        A :class:`Camera` or camera JSON file; default the source's own (the
        demo's) or :func:`default_camera`.
    roi
        ``(x, y, w, h)`` of the subject in the first frame.
    background
        The empty scene: an image or image file; default the source's own (the
        demo's), else the temporal median of 25 frames sampled over the source.
    images, image_every
        Log the input, silhouette and overlay images (every k-th frame).
    progress
        Show a progress bar on stderr.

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

    from .sources import open_source

    if source is None or isinstance(source, (str, os.PathLike)):
        source = open_source(source, start=start, frames=frames)
    model = model or BodyModel.default()
    size = tuple(source.size)
    if camera is None:
        camera = getattr(source, "camera", None) or default_camera(*size)
    elif not isinstance(camera, Camera):
        camera = Camera.load(camera)
    if (camera.width, camera.height) != size:
        raise UserError(f"the camera is {camera.width}x{camera.height}, the frames {size[0]}x{size[1]}")
    if init is not None and not isinstance(init, np.ndarray):
        init = model.load_pose(init)
    if background is not None:
        extractor = SilhouetteExtractor(_load_background(background, size), min_area=config.min_area)
        bg_note = "given"
    elif getattr(source, "background", None) is not None:
        extractor = SilhouetteExtractor(np.asarray(source.background), min_area=config.min_area)
        bg_note = "the source's own"
    else:
        stride = max(1, total // 25) if (total := _length(source)) else 5
        extractor = SilhouetteExtractor(min_area=config.min_area).learn((f.image for f in source), 25, stride)
        bg_note = f"temporal median of 25 frames, every {stride}th"
    tracker = Tracker(model, camera, extractor, config=config, init=init, roi=roi)
    truth = getattr(source, "truth", None)
    metadata = _metadata(source, model, camera, config, start=start, frames=frames, roi=roi,
                         init="given" if init is not None else "automatic", background=bg_note)
    counts = {"frames": 0, "failed": 0, "recovered": 0, "no_person": 0, "start": 0}
    ious: list[float] = []
    errors: list[dict] = []
    total_ms: dict[str, float] = {}
    frame_ms: list[float] = []
    source_ms: list[float] = []
    t0 = time.perf_counter()
    bar = tqdm(source, total=_length(source), unit="frame",
               desc="track", disable=not progress, file=sys.stderr, dynamic_ncols=True)
    try:
        with RunLog(output, metadata=metadata, images=images, image_every=image_every) as log:
            done = time.perf_counter()
            for frame in bar:
                got = time.perf_counter()
                source_ms.append(1e3 * (got - done))
                step = tracker.step(frame.index, frame.image)
                clock = time.perf_counter()
                rec = FrameRecord(frame.index, frame.time_s, {})
                with_images = log.images and log.frames_written % log.image_every == 0
                if with_images:
                    rec.image, rec.silhouette = frame.image, step.silhouette
                if step.result is not None:
                    rec.parts, rec.joints = scene(model, step.params)
                    if with_images:
                        rec.overlay = draw_overlay(frame.image, model, step.params, camera,
                                                   silhouette=step.silhouette,
                                                   mask=step.result.masks[0] if step.result.masks else None)
                if truth is not None:
                    x_true, j_true = truth(frame.index), source.truth_joints(frame.index)
                    rec.ground_truth = {"index": frame.index, "param_names": model.param_names,
                                        "params": x_true.tolist(), "joint_names": model.joint_names,
                                        "joints": j_true.tolist()}
                    if step.result is not None:
                        err = pose_errors(model, step.params, camera, x_true, j_true)
                        rec.ground_truth["errors"] = err
                        errors.append(err)
                step.timings_ms["log"] = 1e3 * (time.perf_counter() - clock)
                rec.fit = _fit_dict(step, frame.time_s, model)
                log.write_frame(rec)
                done = time.perf_counter()
                frame_ms.append(1e3 * (done - got))
                counts["frames"] += 1
                counts[step.status] = counts.get(step.status, 0) + 1
                counts["start"] += step.mode == "start"
                if step.result is not None and np.isfinite(step.result.iou):
                    ious.append(step.result.iou)
                for k, v in step.timings_ms.items():
                    total_ms[k] = total_ms.get(k, 0.0) + v
                if step.result is not None:
                    bar.set_postfix(iou=f"{step.result.iou:.3f}", status=step.status, refresh=False)
    except KeyboardInterrupt:  # the log is closed by now, every frame so far readable
        print(f"interrupted: {counts['frames']} frames in {output}", file=sys.stderr)
        raise
    finally:
        bar.close()
    n = counts["frames"]
    mean = lambda key: float(np.mean([e[key] for e in errors])) if errors else None  # noqa: E731
    return Summary(
        output=os.fspath(output), frames=n, seconds=time.perf_counter() - t0,
        mean_iou=float(np.mean(ious)) if ious else None, failures=counts["failed"],
        recoveries=counts["recovered"], no_person=counts["no_person"], starts=counts["start"],
        joint_2d_px=mean("joint_2d_px"), joint_3d_mm=mean("joint_3d_mm"),
        joint_angle_deg=mean("joint_angle_deg"),
        stage_ms={k: v / n for k, v in total_ms.items()} if n else {},
        frame_ms=frame_ms, source_ms=source_ms)
