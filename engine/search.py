"""``search_frame``: a fit that looks beyond its local basin (covariance-scaled sampling and kinematic flips).

A local fit (:func:`~silpose.engine.fit.fit_frame`) stops in the minimum of
its basin. Following Sminchisescu & Triggs, the search samples new starts
around that minimum along its inflated uncertainty: the inverse of the
Gauss–Newton Hessian H of the energy at the optimum, scaled several times,
so that samples go far along the directions the silhouette hardly
constrains (limbs turning in depth) and little along those it pins down.
To these it adds the discrete ambiguities of one view: each limb mirrored in
depth about its joint's camera ray (its end on the same ray, at the limb's
length from the joint), which a silhouette cannot tell apart, and the whole
body turned about the vertical (which way a silhouette faces is as hard to
tell, and a fit following a turning person can bury the turn in its twists). In
several views it adds the body's mirror image (:func:`mirror_pose`:
turned about, each limb where its opposite was), whose silhouettes differ in
every view only by the feet and which way the knees and elbows bend. All
hypotheses are refined together by :func:`~silpose.engine.fit.fit_batch`; the
best by energy seeds the next round.

A start far from the answer is first fitted by continuation
(:func:`held_fit`): a free fit from there runs away, each limb drawn to the
nearest silhouette pixels, and ends twice as far from the pose as it began.

References
----------
C. Sminchisescu and B. Triggs, "Covariance Scaled Sampling for Monocular 3D
Body Tracking", CVPR 2001.
C. Sminchisescu and B. Triggs, "Kinematic Jump Processes for Monocular 3D
Human Tracking", CVPR 2003.
"""

from __future__ import annotations

import time
import weakref

import numpy as np

from .body import BodyModel
from .camera import Camera
from .fit import FitResult, _observation, _views, fit_batch
from .hypotheses import covariance_samples, heading_turns, kinematic_flips, limb_resets, mirror_pose
from .observation import Observation

#: Default inflation of the standard deviations sqrt(diag H⁻¹)-like of the samples.
SCALE = 8.0
#: The body's turns about the vertical among each round's starts in one view (degrees).
TURNS_DEG = (-90.0, -60.0, -30.0, 30.0, 60.0, 90.0, 180.0)
#: The trust regions of :func:`held_fit` before a search (degrees).
CONTINUATION_DEG = (10.0, 20.0, 40.0)


def search_frame(model: BodyModel, camera, silhouette, init, *, hypotheses: int = 64, rounds: int = 6,
                 scale: float = SCALE, flips: bool = True, turns=None, mirror: bool | None = None,
                 resets: int | None = None, screen_iterations: int = 3, screen_views: int | None = 2,
                 keep: int | None = None, refine_iterations: int = 10,
                 patience: int = 1, gain: float = 0.05, continuation=CONTINUATION_DEG, seed=0,
                 **options) -> FitResult:
    """Fit from ``init``, then search around the optimum with ``hypotheses`` starts per round.

    Parameters
    ----------
    model, camera, silhouette, init
        As :func:`~silpose.engine.fit.fit_frame`; ``init`` may also be a fit's
        :class:`~silpose.engine.fit.FitResult` (the tracker's, held to its
        prediction): the first round then samples around its optimum with its
        H, and refits it (with these ``options``) among the kept hypotheses,
        instead of fitting from it first, alone, and again at
        ``max_iterations=0`` for H (the 4-view demo's searches: 150–450 ms of
        1.4–2.6 s).
    hypotheses : int
        Starts per round: the current best turned about the vertical by each
        of ``turns`` (:func:`heading_turns`), its ``mirror`` image, its kinematic flips (one per
        limb whose flip moves its end by more than 2 cm), ``resets`` with one limb drawn anew
        (:func:`limb_resets`), the rest drawn from N(x*, scale² H⁻¹). All are fitted together
        for ``screen_iterations`` on a coarser mesh of the same body (:func:`screening_model`) in
        ``screen_views`` of the views (:func:`screening_views`) at half
        resolution (:func:`half_resolution`), one
        :func:`~silpose.engine.fit.fit_batch`; the ``keep`` lowest (default
        ``hypotheses // 16``, at least 4) go on for ``refine_iterations`` on
        ``model`` itself (a second one).
    rounds : int
        Rounds of sampling and refinement. A quarter of a round's samples are
        drawn around a second seed: in the first round the free fit from
        ``init`` (without a ``continuation``, ``init`` itself, H there; from a
        :class:`~silpose.engine.fit.FitResult`, none), later the best other
        minimum of the last round. A round that lowers the best
        energy so far by less than the fraction ``gain`` (its best is kept all
        the same) doubles the spread of the next; ``patience`` such rounds in
        a row end the search. Basin study, trials 10–49 from 20°, held fits
        only: IoU ≥ 0.9 in 33 at a median of 1.94 s with ``gain`` 0.05, in 34
        at 2.29 s with 0 (rounds of a few per cent each went on to the sixth).
    mirror : bool, optional
        Include the body's mirror image (:func:`mirror_pose`). By default in
        several views only: there the knees, elbows and feet tell it from the
        pose (mocap, four views, four subjects: 51.7 mm on average without it,
        43.7 with it; dance_a's subject 3, restarted in the mirror, 276 and
        72 mm); in one view they hardly do, and the search took the mirror for
        small gains in energy (eight clips, two subjects: 268 mm without it, 282
        with it).
    resets : int, optional
        Starts per round with one limb's angles drawn uniformly within its limits
        (:func:`limb_resets`). By default, in several views half of those left after the turns,
        the mirror and the flips, and in one view none (basin study, trials 10–49 from 20°: 32 of
        40 at IoU ≥ 0.9 with 18 of them, 31 without). Four-view mocap, four subjects: 33.3 mm
        on average over the six clips without them, 29.9 with them (each as good or better: kick
        34.7 → 26.0, run 46.2 → 42.4; spin, not among them, 22.0 → 23.7).
    scale : float
        Inflation of the sampling standard deviations (steps capped at
        :data:`~.hypotheses.MAX_TURN` radians per angle and :data:`~.hypotheses.MAX_SHIFT` m for the root).
    flips : bool
        Include the kinematic flips (about the first camera's rays).
    turns : sequence of float, optional
        The body's turns (degrees) among the starts; ``()`` for none. By
        default :data:`TURNS_DEG` in one view and none in several: calibrated
        views around the body see which way it faces, and there the turns
        only take the place of samples (mocap, four views: dance_a 54 mm
        without them, 90 with them; jump 48 and 66).
    screen_iterations, keep, refine_iterations : int
        The two stages of each round's refinement (see ``hypotheses``).
    screen_views : int, optional
        How many views the screening ranks in (None: all; see
        :func:`screening_views`). Two: four-view mocap, four subjects × six
        clips, 34.3 mm against 35.8 in all four, a 4-view demo search 0.6 s
        against 0.9–1.1 (run, the one clip worse: 56.4 against 41.2 mm).
    continuation : sequence of float
        The trust regions (degrees) of :func:`held_fit` from ``init``: the search
        goes on from the free fit after them, and keeps the free fit from
        ``init`` among its results (it never returns worse than
        :func:`~silpose.engine.fit.fit_frame`). ``()`` where ``init`` is
        already a fit's optimum (the tracker's). Basin study, trials 0–39 from
        20°, ``gain`` 0: IoU ≥ 0.9 in 32 against 26 without.
    patience : int
        Rounds in a row that find nothing better before the search ends. A
        second such round (patience 2) found nothing on the basin study's 20°
        trials and cost a sixth of the time (3.67 s a frame against 3.06).
    seed
        Seed of the samples (the search is deterministic for a given seed).
    **options
        Passed to :func:`~silpose.engine.fit.fit_frame` and
        :func:`~silpose.engine.fit.fit_batch` (terms, priors, tolerances...).

    Returns
    -------
    FitResult
        The lowest-energy result found, with ``hypotheses`` the number of
        starts fitted (the first fits included) and ``runner_up`` the next
        lowest energies of other minima found (up to 5, ascending).
        ``timings["total_ms"]`` is the whole search's.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, render_silhouette, search_frame
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    >>> sil = render_silhouette(model, model.pose(l_elbow=0.6), camera)
    >>> res = search_frame(model, camera, sil, model.pose(), hypotheses=4, rounds=1, screen_iterations=1,
    ...                    refine_iterations=2, max_iterations=3)
    >>> res.hypotheses, len(res.runner_up) <= 5      # the fits from the start and its held fit, and 4
    (6, True)
    """
    t_start = time.perf_counter()
    if hypotheses < 1 or rounds < 0 or patience < 1:
        raise ValueError(f"hypotheses and patience must be >= 1 and rounds >= 0, got {hypotheses}, {patience} "
                         f"and {rounds}")
    if not 0.0 <= gain < 1.0:
        raise ValueError(f"gain must be in [0, 1), got {gain}")
    if screen_views is not None and screen_views < 1:
        raise ValueError(f"screen_views must be None or >= 1, got {screen_views}")
    cams, sils = _views(camera, silhouette)
    observations = [_observation(c, s) for c, s in zip(cams, sils)]
    rng = np.random.default_rng(seed)
    coarse = screening_model(model)
    halves = [half_resolution(observations[v]) for v in screening_views(cams, screen_views)]
    fitted = init if isinstance(init, FitResult) else None
    init, refit = (init if fitted is None else fitted.params), []   # refit: starts refined with round 1's kept
    if fitted is not None and rounds and np.isfinite(fitted.energy) and fitted.hessian is not None:
        # a fit's optimum: sampled around with its H, and refitted (free) among the first round's kept
        best, other, found, refit = fitted, None, [], [init]
    elif continuation:    # the fit from the held fit leads, the fit from the start seeds (and is kept)
        found = fit_batch(model, cams, observations,
                          [held_fit(model, cams, observations, init, continuation, **options), init], **options)
        best, other = found
    else:
        found = [best := fit_batch(model, cams, observations, [init], **options)[0]]
        other = fit_batch(model, cams, observations, [init], **{**options, "max_iterations": 0})[0]   # H there
    tried, spread, stale = len(found), scale, 0
    cols = options.get("columns")
    turns = (TURNS_DEG if len(cams) == 1 else ()) if turns is None else turns
    mirror = len(cams) > 1 if mirror is None else mirror
    for _ in range(rounds if np.isfinite(best.energy) else 0):
        starts = heading_turns(model, best.params, turns) + ([mirror_pose(model, best.params)] if mirror else [])
        starts += kinematic_flips(model, best.params, cams[0].center) if flips else []
        starts = starts[:hypotheses]
        left = hypotheses - len(starts)
        drawn = left // 2 if resets is None and len(cams) > 1 else min(resets or 0, left)
        starts += limb_resets(model, best.params, drawn, rng, cols)
        n = hypotheses - len(starts)
        share = n // 4 if other is not None and other.hessian is not None else 0
        starts += covariance_samples(model, best, n - share, spread, rng, cols, chains=True)
        starts += covariance_samples(model, other, share, spread, rng, cols)
        screened = fit_batch(coarse, [o.camera for o in halves], halves, starts,
                             **{**options, "max_iterations": screen_iterations})
        screened.sort(key=lambda r: r.energy)
        kept = refit + [r.params for r in screened[:keep or max(4, hypotheses // 16)]]
        results = fit_batch(model, cams, observations, kept, **{**options, "max_iterations": refine_iterations})
        results.sort(key=lambda r: r.energy)
        tried += len(starts) + len(refit)
        # a given fit's energy is of its own objective, not the search's: the first round's best replaces it
        gained = not found or results[0].energy < best.energy * (1 - gain)
        if not found or results[0].energy < best.energy:
            best = results[0]
        found += results
        refit = []
        if gained:
            spread, stale = scale, 0
        else:               # nothing (much) better: look farther, ``patience`` times, before giving up
            spread, stale = 2 * spread, stale + 1
            if stale == patience:
                break
        other = next((r for r in results if r.energy > best.energy * (1 + 1e-6)), None)
    best = min(found, key=lambda r: r.energy if np.isfinite(r.energy) else np.inf)   # the fit from init among them
    energies = np.unique([r.energy for r in found if np.isfinite(r.energy)])
    runner_up = [float(e) for e in energies[energies > best.energy * (1 + 1e-9)][:5]]
    best.hypotheses, best.runner_up = tried, runner_up
    best.timings = {**best.timings, "total_ms": 1e3 * (time.perf_counter() - t_start)}
    return best


def held_fit(model: BodyModel, camera, silhouette, init, sigmas_deg=CONTINUATION_DEG, **options) -> np.ndarray:
    """The pose reached by fits each held to its own start by the reference prior (paper sec. 3),
    of σ = each of ``sigmas_deg`` in turn, on every angle (and as many metres as radians on the
    root's position: a metre's lever): a continuation that lets the best-supported parts move first.

    From the basin study's first 20 starts (every joint 20° from the pose), a free fit ended 26°
    off on average against 13° at the start, its limbs caught on the nearest silhouette pixels,
    and 3 reached IoU ≥ 0.9; held fits of 10°, 20° and 40° ended 8–18° off (6 at IoU ≥ 0.9),
    and a free fit from there reached it in 9.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, render_silhouette
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    >>> sil = render_silhouette(model, model.pose(l_elbow=0.6), camera)
    >>> held_fit(model, camera, sil, model.pose(), (10.0,), max_iterations=3).shape == model.pose().shape
    True
    >>> bool(np.all(held_fit(model, camera, sil, model.pose(), ()) == model.pose()))
    True
    """
    if not all(np.isfinite(sigma) and sigma > 0 for sigma in sigmas_deg):
        raise ValueError(f"the trust regions must be positive degrees, got {tuple(sigmas_deg)}")
    x = np.asarray(init, dtype=np.float64)
    for sigma in sigmas_deg:
        held = {**options, "reference": x, "reference_sigma": np.full(x.size, np.radians(sigma))}
        x = fit_batch(model, camera, silhouette, [x], **held)[0].params
    return x


def screening_views(cameras, count: int | None = 2) -> list[int]:
    """Which views a search ranks its hypotheses in: the first and, of the others, the ``count − 1``
    whose optical axes are nearest to right angles with its own (all of them where there are no more,
    or ``count`` is None). Two views at right angles fix the body's depth and heading; ranking in
    them alone costs half of four views.

    Examples
    --------
    >>> from silpose.engine import Camera
    >>> ring = [Camera.look_at((4 * np.sin(a), 1.5, 4 * np.cos(a)), (0, 1, 0), width=64, height=48)
    ...         for a in np.radians([0, 180, 100, 250])]
    >>> screening_views(ring), screening_views(ring, None)     # 100° from the first, not 180° nor 250°
    ([0, 2], [0, 1, 2, 3])
    """
    if count is None or len(cameras) <= count:
        return list(range(len(cameras)))
    axis = cameras[0].R[2]
    rest = sorted(range(1, len(cameras)), key=lambda k: abs(float(axis @ cameras[k].R[2])))
    return [0] + sorted(rest[:count - 1])


def half_resolution(observation: Observation) -> Observation:
    """The view at half the resolution (each 2 × 2 block of pixels one, set when two or more of
    them are), for screening: a quarter of the pixels to rasterise and to explain; its
    ``pixel_scale`` halved, so that the distance terms weigh what they weigh at full size."""
    cam, mask = observation.camera, observation.silhouette
    h, w = cam.height // 2, cam.width // 2
    if h < 16 or w < 16:
        return observation
    half = Camera(cam.fx / 2, cam.fy / 2, (cam.cx - 0.5) / 2, (cam.cy - 0.5) / 2, w, h, cam.R, cam.t, cam.near)
    blocks = mask[:2 * h, :2 * w].reshape(h, 2, w, 2).sum(axis=(1, 3))
    return Observation(half, blocks >= 2, pixel_scale=observation.pixel_scale / 2)


def screening_model(model: BodyModel) -> BodyModel:
    """The same body (parts, parameters, estimated set) on a mesh of half the rings and segments
    (at least 6 × 8): about a quarter of the nodes and triangles, for ranking hypotheses."""
    key = (model.rings, model.segments, model.estimated.tobytes())
    cached = _SCREENING.get(model)
    if cached is None or cached[0] != key:
        coarse = BodyModel(model.parts, max(6, model.rings // 2), max(8, model.segments // 2),
                           estimated=model.estimated.copy())
        cached = _SCREENING[model] = (key, coarse)
    return cached[1]


_SCREENING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
