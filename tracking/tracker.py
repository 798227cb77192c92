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
4. *detect failure*, an IoU of model and silhouette well below what this
   track usually reaches (the running median of its good frames: how well a
   body explains a silhouette depends on the footage, its shadows, clothes and
   resolution) or an energy far above the running median, and *recover* by
   searching beyond the fit's basin, free of the prediction: hypotheses
   sampled along its inflated covariance plus kinematic flips of the limbs
   (and, in one view, turns of the whole body), refined in batches
   (:func:`~silpose.engine.search.search_frame`, Sminchisescu & Triggs
   2001, 2003); the search's fit wins when its IoU
   is clearly higher (``recovered``), and a frame that still fails is
   logged ``failed``. A weak but not failed fit (an IoU a little under the
   usual) searches too;
5. with no track yet (the first frame, after the person left, after
   ``reinit_after`` failures in a row) *start* automatically: an upright body
   stood where the silhouette's box meets the floor, at several headings and
   leg and arm configurations (arms down, out, up), all fitted in one batch
   (:func:`~silpose.engine.fit.fit_batch`), the best refined in another; a
   weak start is searched once.

:func:`silpose.tracking.run.track` runs a whole source through a tracker into
a run log.
"""

from __future__ import annotations

import math
import statistics
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from silpose.engine import BodyModel, render_silhouettes
from silpose.engine.anatomy import ROOT_DOFS
from silpose.engine.body_size import BodySize, estimate_body_size, scaled_body
from silpose.engine.fit import FitResult, fit_batch, fit_frame
from silpose.engine.likelihood import SURROUNDING_VIEWS, default_terms
from silpose.engine.search import search_frame
from silpose.engine.observation import Observation
from silpose.engine.metrics import iou
from silpose.engine.silhouette import SilhouetteExtractor, Subject, clean, smooth_silhouette

from .start import headings_facing, standing_poses
from .subject import SubjectConfig, SubjectTracker

__all__ = ["Step", "Tracker", "TrackerConfig"]

D = math.pi / 180
#: The reference prior's σ of the root rotation (degrees) in fewer views than ``SURROUNDING_VIEWS`` and
#: in as many. A view hardly sees which way the body faces (nor do two facing each other), and holds it
#: to the prediction; views around the body see it, and 3° there lags a turning walker (4-view demo, 60
#: frames: 30 mm at 3°, 16 at 10°; four-view mocap, four subjects: 38.3 mm at 3°, 35.8 at 10°).
ROOT_SIGMA_DEG = (3.0, 10.0)
#: The threads that extract the views of a frame (each view its own extractor and subject tracker).
_EXTRACTION = ThreadPoolExecutor(max_workers=4, thread_name_prefix="silpose-extract")


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of a :class:`Tracker` (logged with every run)."""

    terms: tuple | None = None              #: likelihood terms (None: :func:`~silpose.engine.likelihood.default_terms`)
    max_iterations: int = 30                #: per fit
    start_iterations: int = 8               #: per candidate of the automatic start
    start_refine: int = 3                   #: best candidates then fitted to the end
    smoothing: float | None = None          #: skeleton pruning threshold (None: automatic)
    min_area: int = 300                     #: px; a smaller subject counts as no person
    min_iou: float = 0.4                    #: a fit below this IoU has failed, whatever the track
    iou_threshold: float = 0.75             #: ... as has one below this and ``iou_drop`` under the usual
    iou_drop: float = 0.12                  #: ... IoU of the track (the running median of its good frames)
    retry_iou: float = 0.88                 #: below this IoU and ``retry_drop`` under the usual one,
    retry_drop: float = 0.03                #: ... the search is tried too (the best fit wins)
    energy_jump: float = 4.0                #: a fit above this × the running median energy, and weak, has failed
    energy_window: int = 15                 #: good frames in the running medians
    search_hypotheses: int = 32             #: hypotheses per round of a weak frame's search
    search_rounds: int = 1                  #: its rounds (a second doubled the cost for no IoU on real footage)
    reinit_after: int = 3                   #: failures in a row before a fresh start
    start_headings_deg: tuple = tuple(range(-150, 181, 30))
    start_arms_deg: tuple = (90.0, 160.0)   #: arms raised sideways (besides down) in the start's candidates
    search_margin: float = 0.01             #: IoU by which a search's fit must beat the first to replace it
    seed: int = 0                           #: of the search's samples
    velocity: float = 0.5                   #: damping of the constant-velocity prediction
    root_velocity: float = 0.5              #: ... of the root's (position, heading, tilt)
    reference: bool = True                  #: pull each fit weakly towards its prediction
    reference_sigma_deg: float = 30.0       #: ... by this much per joint angle
    reference_sigma_root_deg: float | None = None   #: ... and per root rotation (None: :data:`ROOT_SIGMA_DEG`)
    reference_sigma_m: float = 0.05         #: ... and in the root translation
    rest_prior: bool = True                 #: broad anatomical prior (keeps hidden limbs plausible)
    body_size_frames: int = 8               #: good frames of the subject alone measuring its size (0: never)
    body_size_range: tuple = (0.8, 1.2)     #: height scales adopted (outside: logged, not used)
    sigma_height_px: float | None = 200.0   #: subject height in px down to which the distance terms' σ hold
                                            #: in pixels (below, in units of the height; None: always pixels)


@dataclass
class Step:
    """What the tracker did with one frame (per view: silhouettes, subjects, IoUs)."""

    index: int
    status: str                    # converged, max_iterations, ..., recovered, failed, no_person
    mode: str                      # "start" (automatic or given start), "track", or "none"
    silhouettes: list              # per view, the smoothed mask fitted (empty where no subject)
    result: FitResult | None       # the fit kept (None for no_person)
    subjects: list                 # per view, the Subject chosen (None where none)
    restarts: int = 0
    timings_ms: dict = field(default_factory=dict)
    view_ious: list = field(default_factory=list)  # per view, IoU of the kept fit (None where unseen)
    identities: list = field(default_factory=list)  # per view, the SubjectState (tracking, merged, lost, ...)
    body_size: dict | None = None  # the size measured (and adopted) at this frame, if any

    @property
    def params(self) -> np.ndarray | None:
        return None if self.result is None else self.result.params

    @property
    def silhouette(self) -> np.ndarray:
        """The first view's silhouette."""
        return self.silhouettes[0]

    @property
    def subject(self) -> Subject | None:
        """The first view's subject."""
        return self.subjects[0]


def _iou_key(res: FitResult) -> tuple:
    """Order fits by IoU with the silhouette, then by (lower) energy."""
    iou = res.iou if np.isfinite(res.iou) else -1.0
    return (round(float(iou), 3), -res.energy if np.isfinite(res.energy) else -np.inf)


class Tracker:
    """Tracks one person through a sequence, a :meth:`step` per frame.

    Parameters
    ----------
    model
        The body model fitted (its ``estimated`` parameters).
    cameras : Camera or list of Camera
        The calibrated camera of each view (one fit over all views per frame).
    extractors : SilhouetteExtractor or list of SilhouetteExtractor
        One per view, each with a background already (given or learned).
    config : TrackerConfig
    init : (P,) float, optional
        The pose to start from on the first frame (else the automatic start).
    roi : (x, y, w, h), optional
        Where the subject is in the first frame of the first view (else the
        largest component, and in every other view the one that best overlaps
        the first fit).
    """

    def __init__(self, model: BodyModel, cameras, extractors, *,
                 config: TrackerConfig = TrackerConfig(), init=None, roi=None):
        self.cameras = list(cameras) if isinstance(cameras, (list, tuple)) else [cameras]
        self.extractors = list(extractors) if isinstance(extractors, (list, tuple)) else [extractors]
        if len(self.cameras) != len(self.extractors):
            raise ValueError(f"{len(self.cameras)} cameras but {len(self.extractors)} extractors")
        self.model, self.config = model, config
        self.camera = self.cameras[0]   # the view the automatic start stands the body in
        self.init = None if init is None else model.check(init)
        self.roi = roi
        self.good: deque[tuple[int, np.ndarray]] = deque(maxlen=2)   # (index, params) of the last good fits
        self.energies: deque[float] = deque(maxlen=config.energy_window)
        self.ious: deque[float] = deque(maxlen=config.energy_window)
        self.failures_in_a_row = 0
        self._fitted = False
        self.identity = [SubjectTracker(SubjectConfig(min_area=config.min_area)) for _ in self.cameras]
        self.size: BodySize | None = None     # the person's size, once measured
        #: the camera was calibrated from this person at the model's stature: only widths are measured
        self.height_known = False
        self._size_samples: list = []
        self._seen_views: list = []
        self._facing: float | None = None     # heading (rad) a restart of a still-followed person keeps to
        self._rest, self._resized = model.rest_pose(), False   # resized in one view: no reference next
        sigma = np.full(len(model.param_names), config.reference_sigma_deg * D)
        sigma[:3] = config.reference_sigma_m
        root = config.reference_sigma_root_deg
        sigma[3:6] = (ROOT_SIGMA_DEG[len(self.cameras) >= SURROUNDING_VIEWS] if root is None else root) * D
        self._reference_sigma = sigma
        self._terms = default_terms(len(self.cameras)) if config.terms is None else config.terms

    # ------------------------------------------------------------------ one frame
    def step(self, index: int, images, masks=None) -> Step:
        """Extract, smooth, predict, fit, check and if needed recover or restart, for one frame.

        ``images`` holds one image per view (a single image for one view); ``masks``
        (the same) the user's own silhouettes, which replace background subtraction.
        """
        images = [images] if isinstance(images, np.ndarray) else list(images)
        if len(images) != len(self.cameras):
            raise ValueError(f"{len(images)} images for {len(self.cameras)} views")
        timings = {}
        clock = time.perf_counter()

        def lap(stage):
            nonlocal clock
            now = time.perf_counter()
            timings[stage] = timings.get(stage, 0.0) + 1e3 * (now - clock)
            clock = now

        tracking = bool(self.good)
        prediction = self.predict(index) if tracking else None
        priors = render_silhouettes(self.model, prediction, self.cameras) if tracking else [None] * len(self.cameras)
        lap("predict")
        raws, subjects, identities = self._extract(images, priors, masks)
        lap("extract")
        seen = [v for v, s in enumerate(subjects) if s is not None and s.area >= self.config.min_area]
        self._seen_views = seen
        if not seen or 0 not in seen and not tracking:  # the first view places the automatic start
            self.lose()
            return Step(index, "no_person", "none", [np.zeros_like(r) for r in raws], None, subjects, 0,
                        timings, [None] * len(images), identities)
        masks = [smooth_silhouette(r, self.config.smoothing) if v in seen else np.zeros_like(r)
                 for v, r in enumerate(raws)]
        # each Observation's distance field serves every fit of the frame
        target = [Observation(self.cameras[v], masks[v], pixel_scale=self._pixel_scale(masks[v])) for v in seen]
        lap("smooth")
        fits: list[FitResult] = []
        mode = "track" if tracking else "start"
        reference, self._resized = (None if self._resized else prediction), False   # see resize()
        first = self._fit(target, prediction, fits, reference=reference) if tracking else self.start(target, fits)
        best, restarts = first, 0
        if self.weak(first):                            # look beyond the first fit's (or start's) basin
            found = self._search(target, first, fits, index)
            best, restarts = self.prefer(first, found), found.hypotheses - 1
        recovered = tracking and best is not first      # a start that searched is still a start
        self._fitted = True
        status = self._judge(index, best, recovered=recovered)
        model = self.model
        size = self._measure_size(status, masks[0], best.params, identities[0])   # once, timed as fit
        if size is not None:
            size = {**size.to_dict(), "adopted": self.model is not model, "height_known": self.height_known}
        distance = sum(r.timings.get("fields_ms", 0.0) for r in fits)
        lap("fit")
        timings["fit"] -= distance
        timings["distance"] = distance
        view_ious = [None] * len(images)
        for v, fitted in zip(seen, best.masks or []):
            view_ious[v] = iou(fitted, masks[v])
        return Step(index, status, mode, masks, best, subjects, restarts, timings, view_ious,
                    identities, size)

    def _pixel_scale(self, mask: np.ndarray) -> float:
        """The distance terms' unit in this view (:class:`~silpose.engine.observation.Observation`):
        1 for a silhouette ``sigma_height_px`` tall or taller, else its height over that.

        The data terms count pixels, the priors metres and radians: without this, a
        person 85 px tall weighs the priors (200/85)² ≈ 5.5 times more against the
        data than the same person 200 px tall, and the fit lags the prediction
        (the height measured, not the model's projected one, which an estimated
        camera can get wrong: on real footage that did worse, 0.62 IoU against 0.64).

        Examples
        --------
        >>> from silpose.engine import BodyModel, Camera
        >>> tr = Tracker(BodyModel.default(), Camera.look_at((0, 1, 5), (0, 1, 0), width=64, height=48),
        ...              SilhouetteExtractor())
        >>> mask = np.zeros((480, 640), bool); mask[100:150] = True
        >>> tr._pixel_scale(mask), tr._pixel_scale(np.ones((480, 640), bool))
        (0.25, 1.0)
        """
        rows = np.flatnonzero(mask.any(axis=1))
        if self.config.sigma_height_px is None or rows.size == 0:
            return 1.0
        return min(1.0, float(rows[-1] - rows[0] + 1) / self.config.sigma_height_px)

    def _measure_size(self, status: str, mask: np.ndarray, params: np.ndarray, identity) -> BodySize | None:
        """After ``body_size_frames`` good frames with the subject alone in the first view, the
        person's size (:func:`~silpose.engine.body_size.estimate_body_size`, all those frames
        together), measured once and adopted when within ``body_size_range``: the tracker's
        model becomes the scaled body."""
        n = self.config.body_size_frames
        if not n or self.size is not None or status == "failed" or identity.state != "tracking" \
                or 0 not in self._seen_views:
            return None
        self._size_samples.append((mask, params))
        if len(self._size_samples) < n:
            return None
        masks, poses = zip(*self._size_samples)
        try:
            self.size = estimate_body_size(self.model, self.camera, masks, poses,
                                           height_scale=1.0 if self.height_known else None)
        except ValueError:
            self._size_samples.clear()
            return None
        lo, hi = self.config.body_size_range
        if lo <= self.size.height_scale <= hi and lo <= self.size.width_scale <= hi:
            self.resize(*scaled_body(self.model, self.size.height_scale, self.size.width_scale))
        return self.size

    def resize(self, model: BodyModel, rest: np.ndarray) -> None:
        """Track on with another body (same parameter layout): its shape and proportions
        replace those of the good poses kept, the joint parameters stay. In one view the next fit has no
        reference: the root stood where the old body fitted, nearer or farther than the new one does (views
        around the body fix its place: free there, 4-view mocap did worse, 39.5 mm against 33.3)."""
        keep = ~model.joint_mask
        self.good = deque([(i, np.where(keep, rest, x)) for i, x in self.good], maxlen=self.good.maxlen)
        self.model, self._rest, self._resized = model, rest.copy(), len(self.cameras) == 1

    def _extract(self, images: list, priors: list, masks=None) -> tuple[list, list, list]:
        """Each view's raw silhouette, subject and identity state: the chosen person's pixels
        among the foreground's blobs (:class:`~silpose.tracking.subject.SubjectTracker`: the
        ``roi``'s blob in the first view of the first frame, then gated by the prior, colour
        and motion; only the prior's pixels of a merged blob; nothing when lost). Views of their
        own extractors are extracted in threads (OpenCV and numpy's array work frees the GIL)."""
        def view(v):
            roi = self.roi if not self._fitted and v == 0 else None   # the user's box picks the subject
            foreground = self.extractors[v].segment(images[v]) if masks is None else clean(
                np.asarray(masks[v] if not isinstance(masks, np.ndarray) else masks, bool), self.extractors[v].morphology)
            raw, state = self.identity[v].choose(foreground, images[v], priors[v], roi)
            return raw, state.subject(raw), state
        apart = len(images) > 1 and len({id(e) for e in self.extractors}) == len(images)
        done = list((_EXTRACTION.map if apart else map)(view, range(len(images))))
        return tuple(map(list, zip(*done)))

    def _judge(self, index: int, best: FitResult, *, recovered: bool) -> str:
        """The frame's status; a good fit joins the track, a failed one counts towards a restart."""
        if self.failed(best):
            self.failures_in_a_row += 1
            # no fresh start (seconds of fits) while the subject is still followed: the next
            # frames track on from the last good pose; only a long run of failures starts afresh
            followed = any(t.state in ("tracking", "merged") for t in self.identity)
            limit = self.config.reinit_after * (4 if followed else 1)
            if self.failures_in_a_row >= limit:
                self.lose(float(self.good[-1][1][self.model.index["root_ry"]]) if followed and self.good else None)
            elif followed and np.all(np.isfinite(best.params)):
                # the person is still there: predict from this fit, not from an ever older pose
                # that the reference prior would hold the next fits to
                self.good.append((index, best.params))
            return "failed"
        self.failures_in_a_row = 0
        self.good.append((index, best.params))
        self.energies.append(best.energy)
        self.ious.append(best.iou)
        return "recovered" if recovered else best.status

    def lose(self, heading: float | None = None) -> None:
        """Forget the track: the next frame with a person starts afresh, at any heading or within 90°
        of ``heading`` (radians; :func:`~.start.headings_facing`)."""
        self._facing = heading
        self.good.clear()
        self.energies.clear()
        self.ious.clear()
        self.failures_in_a_row = 0

    # ------------------------------------------------------------------ pieces
    def predict(self, index: int) -> np.ndarray:
        """Constant velocity of the joint parameters from the last two good fits, within the limits.

        The velocity is damped by ``config.velocity`` for the joints (parameters
        the silhouette does not see would otherwise keep drifting) and by
        ``root_velocity`` for the root; shape and proportions are carried over
        unchanged.
        """
        (i1, x1) = self.good[-1]
        if len(self.good) < 2:
            return x1.copy()
        (i0, x0) = self.good[0]
        x = x1.copy()
        j = self.model.joint_mask
        root = np.arange(x.size) < len(ROOT_DOFS)
        damping = np.where(root, self.config.root_velocity, self.config.velocity)[j]
        x[j] += damping * (x1[j] - x0[j]) * (index - i1) / (i1 - i0)
        return np.clip(x, *self.model.limits)

    def usual_iou(self) -> float | None:
        """The track's running median IoU (None before five good frames)."""
        return statistics.median(self.ious) if len(self.ious) >= 5 else None

    def failed(self, res: FitResult) -> bool:
        """A non-finite fit, an IoU below ``min_iou``, or below both ``iou_threshold`` and
        ``iou_drop`` under the track's usual IoU (:meth:`usual_iou`), or an energy over
        ``energy_jump`` × the running median with an IoU under the search's bar (:meth:`weak`).
        The energies of a clean silhouette are small (the demo's about 0.3), so that a fit a
        little off, still at the usual IoU, can be four times the median: the demo's turning
        walker had two such frames at IoU 0.885 against a usual 0.9.

        Examples
        --------
        >>> from silpose.engine import BodyModel, Camera
        >>> from silpose.engine.fit import FitResult
        >>> cam = Camera.look_at((0, 1, 5), (0, 1, 0), width=64, height=48)
        >>> tr = Tracker(BodyModel.default(), cam, SilhouetteExtractor())
        >>> fit = lambda iou: FitResult(tr.model.rest_pose(), 1.0, {}, 3, True, "xtol", iou=iou)
        >>> tr.failed(fit(0.7)), tr.failed(fit(0.3))    # no track yet: only min_iou
        (False, True)
        >>> tr.ious.extend([0.92, 0.9, 0.91, 0.9, 0.93])   # a clean silhouette: 0.7 is a failure
        >>> tr.failed(fit(0.7))
        True
        >>> tr.lose(); tr.ious.extend([0.7, 0.72, 0.68, 0.7, 0.69])   # real footage: 0.7 is usual
        >>> tr.failed(fit(0.65)), tr.failed(fit(0.5))
        (False, True)
        >>> tr.lose(); tr.ious.extend([0.9] * 5); tr.energies.extend([0.2] * 5)   # energy 1.0: a jump
        >>> tr.failed(fit(0.89)), tr.failed(fit(0.85))    # ... at the usual IoU, and under the bar
        (False, True)
        """
        cfg = self.config
        if not (np.isfinite(res.energy) and np.isfinite(res.iou)) or res.iou < cfg.min_iou:
            return True
        usual = self.usual_iou()
        floor = cfg.min_iou if usual is None else min(cfg.iou_threshold, usual - cfg.iou_drop)
        if res.iou < floor:
            return True
        if len(self.energies) >= 3 and res.energy > cfg.energy_jump * max(statistics.median(self.energies), 1e-9):
            return res.iou < self._search_bar()
        return False

    def _search_bar(self) -> float:
        """``retry_iou``, or ``retry_drop`` under the usual IoU where that is lower."""
        usual = self.usual_iou()
        return self.config.retry_iou if usual is None else min(self.config.retry_iou, usual - self.config.retry_drop)

    def weak(self, res: FitResult) -> bool:
        """Failed, or an IoU below ``retry_iou`` and ``retry_drop`` under the usual IoU: worth a search."""
        return self.failed(res) or res.iou < self._search_bar()

    def prefer(self, first: FitResult, found: FitResult) -> FitResult:
        """The search's fit if it explains the silhouette ``search_margin`` better (IoU) than the
        first fit, else the first: in one view a flipped limb or a turned body explains a silhouette
        about as well, and a near tie keeps the track's own continuity (1-view mocap, 30 frames:
        235 mm on average over the eight clips with 0.01, 258 with any gain).

        Examples
        --------
        >>> from silpose.engine import BodyModel, Camera
        >>> from silpose.engine.fit import FitResult
        >>> tr = Tracker(BodyModel.default(), Camera.look_at((0, 1, 5), (0, 1, 0), width=64, height=48),
        ...              SilhouetteExtractor())
        >>> fit = lambda iou: FitResult(tr.model.rest_pose(), 1.0, {}, 3, True, "xtol", iou=iou)
        >>> [tr.prefer(fit(a), fit(b)).iou for a, b in ((0.8, 0.805), (0.8, 0.83), (float("nan"), 0.5))]
        [0.8, 0.83, 0.5]
        """
        if not np.isfinite(first.iou) or found.iou >= first.iou + self.config.search_margin:
            return found
        return first

    def _options(self, iterations: int | None = None, reference=None) -> dict:
        cfg = self.config
        return dict(terms=self._terms, max_iterations=iterations or cfg.max_iterations,
                    reference=reference if cfg.reference else None, reference_sigma=self._reference_sigma,
                    rest=cfg.rest_prior)

    def _fit(self, target: list[Observation], init, fits: list, iterations: int | None = None, *,
             reference=None) -> FitResult:
        res = fit_frame(self.model, [t.camera for t in target], target, init,
                        **self._options(iterations, reference))
        fits.append(res)
        return res

    def _fits(self, target: list[Observation], inits: list, fits: list, iterations: int | None = None, *,
              reference=None) -> list[FitResult]:
        """Fits from every start at once (:func:`~silpose.engine.fit.fit_batch`)."""
        results = fit_batch(self.model, [t.camera for t in target], target, inits,
                            **self._options(iterations, reference))
        fits.append(results[0])  # the batch's timings are shared by its members
        return results

    def _search(self, target: list[Observation], init: FitResult, fits: list, index: int) -> FitResult:
        """Covariance-scaled samples, kinematic flips and (in one view) turns around the fit ``init``, refined
        in batches (:func:`~silpose.engine.search.search_frame`), without the pull towards the
        prediction: a weak fit may be weak because the prediction is wrong. Held to it (σ 3° for
        the heading), a single view's search never turned a walker that the track had left
        facing the wrong way: the demo's 150 frames ended 80° off (IoU 0.771 over the last 50,
        8 failed frames); without it, 0.901 and none."""
        cfg = self.config
        res = search_frame(self.model, [t.camera for t in target], target, init,
                           hypotheses=cfg.search_hypotheses, rounds=cfg.search_rounds, seed=[cfg.seed, index],
                           continuation=(), **self._options())
        fits.append(res)
        return res

    def start(self, target: list[Observation], fits: list) -> FitResult:
        """The first fit of a track: from ``init`` if given (once), else the automatic start."""
        if self.init is not None:
            init, self.init = self.init, None
            return self._fit(target, init, fits, reference=init)
        cfg = self.config
        candidates = standing_poses(self.model, [t.camera for t in target], [t.silhouette for t in target],
                                    self._rest, headings_deg=headings_facing(cfg.start_headings_deg, self._facing),
                                    arms_deg=cfg.start_arms_deg)
        quick = sorted(self._fits(target, candidates, fits, self.config.start_iterations),
                       key=_iou_key, reverse=True)
        chosen = [q.params for q in quick[: self.config.start_refine]]
        return max(self._fits(target, chosen, fits, reference=np.stack(chosen)), key=_iou_key)
