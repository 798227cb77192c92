"""``fit_frame`` and ``fit_batch``: the model fitted to one frame's silhouettes (paper sections 3–4).

The energy is f(x) = Σ_views Σ_terms e_term + f_p(x) (eq. 1 and section 3),
minimised over the estimated parameters by the bound-constrained trust-region
Levenberg–Marquardt of :mod:`optimizer`. Each silhouette's distance field is
built once; every evaluation renders the model into the z-buffer, finds the
visible nodes and triangles and sums the terms' gradients and Hessians.
``fit_batch`` runs B such fits from B starts together, every step one
batched evaluation of all running fits (one kernel launch per stage);
``fit_frame`` is its one-start case.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from . import likelihood as lk
from .body import BodyModel
from .camera import Camera, raster_groups
from .metrics import iou
from .optimizer import Evaluation, minimize_batch
from .prior import SIGMA_REFERENCE, non_penetrations, reference_pull, rest_prior


#: Default ``ptol`` of :func:`fit_frame`, pixels: a step that moves no node of
#: the model by more than this is below what the silhouette can tell.
PTOL = 0.5

#: Most (pose, view) members evaluated in one batch: views are batched together up to this
#: many members. Beyond it the batch's temporaries outgrow what the heap keeps (the default
#: body, B = 144: the 4-view start's 36 candidates in all views took 13.8–16.1 s, against
#: 11.2–12.7 s one view at a time).
BATCH_MEMBERS = 64


@dataclass
class FitResult:
    params: np.ndarray
    energy: float
    terms: dict
    iterations: int
    converged: bool
    status: str
    lam: float = float("nan")
    iou: float = float("nan")
    history: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    masks: list | None = None   # the model's silhouette in each view at ``params``
    hessian: np.ndarray | None = None   # Gauss–Newton H over the estimated parameters at ``params``
    hypotheses: int = 1         # starts fitted to reach this result (search_frame: all it tried)
    runner_up: list = field(default_factory=list)   # search_frame: the next best energies found


def _views(camera, silhouette):
    cams = list(camera) if isinstance(camera, (list, tuple)) else [camera]
    sils = list(silhouette) if isinstance(silhouette, (list, tuple)) else [silhouette]
    if len(cams) != len(sils):
        raise ValueError(f"got {len(cams)} cameras but {len(sils)} silhouettes")
    if not cams:
        raise ValueError("fit_frame needs at least one view")
    return cams, sils


def _observation(camera: Camera, silhouette) -> lk.Observation:
    """The view's :class:`observation.Observation`: given (fields already built, reused) or made."""
    if isinstance(silhouette, lk.Observation):
        if silhouette.camera is not camera:
            raise ValueError("an Observation passed as a silhouette must be of the same camera")
        return silhouette
    return lk.Observation(camera, silhouette)


def fit_frame(model: BodyModel, camera, silhouette, init, terms=("area", "attraction"), *,
              sigma: dict | None = None, columns=None, max_iterations: int = 30,
              penetration: bool = True, reference=None, reference_sigma=SIGMA_REFERENCE,
              rest: bool = False, area_second_order: bool = False,
              scaling: str = "diag", lam0: float = 1e-3, ftol: float = 1e-4, xtol: float = 1e-5,
              gtol: float = 1e-6, ptol: float = PTOL, callback=None) -> FitResult:
    """Fit ``model`` to the silhouette(s) from ``init``.

    Parameters
    ----------
    model : BodyModel
    camera : Camera or list of Camera
        One camera, or the calibrated cameras of one scene; the terms sum over views.
    silhouette : bool (H, W) or list of them
        Target silhouettes, one per camera, each of that camera's size; or
        :class:`observation.Observation` s, whose distance fields are then
        reused across fits of the same frame (restarts, start candidates).
    init : (P,) float
        Start; clipped into the limits with a warning if outside.
    terms : sequence of str
        Likelihood terms of :data:`likelihood.TERMS`; the paper's pair by default.
    sigma : dict, optional
        σ per term (overrides :data:`likelihood.SIGMA`).
    columns : int array, optional
        Indices of the estimated parameters (default ``model.estimated``).
    penetration : bool
        Add the non-penetration prior.
    reference : (P,) float, optional
        Adds a weak pull towards this pose (e.g. the prediction), with σ
        ``reference_sigma`` (a scalar, or one per parameter).
    rest : bool
        Adds the broad anatomical prior towards the rest pose (:func:`prior.rest_prior`).
    area_second_order : bool
        Add eq. 8's second-order part to the area Hessian.
    scaling, lam0, ftol, xtol, gtol, ptol
        Passed to :func:`optimizer.minimize`. The energy is piecewise constant
        at the pixel scale (the z-buffer's area), so the tolerances are loose:
        a relative decrease below ``ftol`` ends the fit, and so does an
        accepted step that moves none of the model's projected nodes (of all
        views, in front of the camera) by more than ``ptol`` pixels.

    Returns
    -------
    FitResult
        ``status`` says why it stopped, or what was wrong with the frame (an
        empty silhouette gives ``converged=False`` and the start unchanged).

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, fit_frame, render_silhouette
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    >>> silhouette = render_silhouette(model, model.pose(l_elbow=0.6), camera)
    >>> res = fit_frame(model, camera, silhouette, model.pose(l_elbow=0.4), max_iterations=3)
    >>> res.iterations <= 3, res.energy <= res.history[0]["energy"]
    (True, True)
    """
    forward = None if callback is None else (lambda member, x, record: callback(x, record))
    return fit_batch(model, camera, silhouette, [init], terms, sigma=sigma, columns=columns,
                     max_iterations=max_iterations, penetration=penetration, reference=reference,
                     reference_sigma=reference_sigma, rest=rest, area_second_order=area_second_order,
                     scaling=scaling, lam0=lam0, ftol=ftol, xtol=xtol, gtol=gtol, ptol=ptol,
                     callback=forward)[0]


def fit_batch(model: BodyModel, camera, silhouette, inits, terms=("area", "attraction"), *,
              sigma: dict | None = None, columns=None, max_iterations: int = 30,
              penetration: bool = True, reference=None, reference_sigma=SIGMA_REFERENCE,
              rest: bool = False, area_second_order: bool = False,
              scaling: str = "diag", lam0: float = 1e-3, ftol: float = 1e-4, xtol: float = 1e-5,
              gtol: float = 1e-6, ptol: float = PTOL, callback=None) -> list[FitResult]:
    """:func:`fit_frame` from B starts ``inits`` (B, P) at once: B fits stepped together.

    Every step evaluates the trial poses of all running fits, in every view, in one
    batch (one kernel launch per stage for all the views of one image size:
    placement and projection, the z-buffers, visibility, the per-part sums;
    field sampling and the nearest nodes once per view) and solves their damped
    systems together. Each fit keeps its own λ, bounds and stopping
    (:func:`optimizer.minimize_batch`); one that stops leaves the batch. Each
    result is what :func:`fit_frame` gives from that start. The parameters
    are :func:`fit_frame`'s, except that ``reference`` may also be one pose
    per start, (B, P), and ``callback(member, x, record)`` stops a member by
    returning True. ``timings`` are the batch's, shared by its results.

    Examples
    --------
    >>> from silpose.engine import BodyModel, Camera, fit_batch, render_silhouette
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    >>> truth = model.pose(l_elbow=0.6)
    >>> starts = [model.pose(l_elbow=0.3), model.pose(l_elbow=0.9)]
    >>> results = fit_batch(model, camera, render_silhouette(model, truth, camera), starts, max_iterations=3)
    >>> len(results), all(r.iterations <= 3 for r in results)
    (2, True)
    """
    t_start = time.perf_counter()
    terms = lk.check_terms(terms)
    cams, sils = _views(camera, silhouette)
    observations = [_observation(c, s) for c, s in zip(cams, sils)]
    starts = [_start(model, x) for x in (inits if len(inits) else [])]
    cols = np.flatnonzero(model.estimated) if columns is None else np.asarray(columns, dtype=int)
    if any(o.area == 0 for o in observations):
        return [FitResult(x0, float("nan"), {}, 0, False, "empty silhouette: nothing to fit") for x0 in starts]
    sig = {**lk.SIGMA, **(sigma or {})}
    t_fields = time.perf_counter()
    if "attraction" in terms:
        for o in observations:
            o.distance  # noqa: B018  (built once per frame, reused by every evaluation)
    t_fields = time.perf_counter() - t_fields
    options = {name: (sig[name], {"second_order": area_second_order} if name == "area" else {}) for name in terms}
    if reference is not None:
        reference = np.asarray(reference, dtype=np.float64)
        reference = np.broadcast_to(reference, (len(starts), len(model.param_names))) if reference.ndim == 1 \
            else reference
        if reference.shape != (len(starts), len(model.param_names)):
            raise ValueError(f"reference must be one pose (P,) or one per start (B, P), got {reference.shape}")
    priors = {"penetration": penetration, "reference": reference, "reference_sigma": reference_sigma, "rest": rest}
    energy = _Energy(model, observations, options, cols, starts, priors)
    lo, hi = model.limits
    t_opt = time.perf_counter()
    runs = minimize_batch(energy, [x0[cols] for x0 in starts], lo[cols], hi[cols], max_iterations=max_iterations,
                          lam0=lam0, scaling=scaling, ftol=ftol, xtol=xtol, gtol=gtol, ptol=ptol,
                          names=[model.param_names[c] for c in cols], callback=callback)
    t_opt = time.perf_counter() - t_opt
    timings = {"fields_ms": 1e3 * t_fields, "optimize_ms": 1e3 * t_opt,
               "evaluations": sum(len(r.history) + 1 for r in runs),
               "total_ms": 1e3 * (time.perf_counter() - t_start)}
    results = []
    for m, res in enumerate(runs):
        masks = [raster.mask for raster in res.evaluation.detail]   # rendered at res.x by its evaluation
        score = float(np.mean([iou(mask, o.silhouette) for mask, o in zip(masks, observations)]))
        results.append(FitResult(energy.full(res.x, m), res.energy, dict(res.evaluation.terms), res.iterations,
                                 res.converged, res.status, res.lam, score, res.history,
                                 {**timings, "evaluations": len(res.history) + 1} if len(runs) == 1 else timings,
                                 masks, res.evaluation.hessian))
    return results


def _start(model: BodyModel, init) -> np.ndarray:
    """``init`` checked and clipped into the joint limits (with a warning naming what was outside)."""
    x0 = np.asarray(init, dtype=np.float64)
    if x0.shape != (len(model.param_names),):
        raise ValueError(f"init must have shape ({len(model.param_names)},), got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("init has NaN or infinite parameters")
    lo, hi = model.limits
    outside = np.flatnonzero((x0 < lo) | (x0 > hi))
    if outside.size:
        warnings.warn("init outside the joint limits, clipped: "
                      + ", ".join(model.param_names[i] for i in outside[:6]), stacklevel=4)
    return np.clip(x0, lo, hi)


class _Energy:
    """f(x) of :func:`fit_batch` at the trial points of some of its members, evaluated as one batch."""

    def __init__(self, model: BodyModel, observations, options: dict, cols, starts, priors: dict):
        self.model, self.observations, self.options, self.cols = model, observations, options, cols
        self.starts, self.priors = starts, priors
        self.kinds = raster_groups([o.camera for o in observations])   # the views that can share a batch

    def full(self, xe, member: int) -> np.ndarray:
        x = self.starts[member].copy()
        x[self.cols] = xe
        return x

    def __call__(self, xes, members) -> list[Evaluation]:
        model, cols, priors = self.model, self.cols, self.priors
        xs = [self.full(xe, m) for xe, m in zip(xes, members)]
        kins = [model.kinematics(x) for x in xs]
        seen = [{} for _ in xs]        # per pose: view → (its terms, image points in front, raster)
        per_batch = max(1, BATCH_MEMBERS // len(xs))
        groups = [kind[i:i + per_batch] for kind in self.kinds for i in range(0, len(kind), per_batch)]
        for group in groups:           # views of one image size and near plane, every pose in each: one batch
            observations = [self.observations[v] for v in group for _ in xs]
            views = lk.view_models(model, [x for _ in group for x in xs], [o.camera for o in observations], cols,
                                   [k for _ in group for k in kins])
            for i, (view, terms) in enumerate(zip(views, lk.evaluate_batch(views, observations, self.options))):
                v, b = group[i // len(xs)], i % len(xs)
                seen[b][v] = (terms, np.where(view.projection.in_front[:, None], view.projection.xy, 0.0),
                              view.raster)
        ordered = [[s[v] for v in sorted(s)] for s in seen]   # in the views' order, whatever their batches
        contributions = [[t for terms, _, _ in o for t in terms.items()] for o in ordered]
        points = [[p for _, p, _ in o] for o in ordered]
        rasters = [[r for _, _, r in o] for o in ordered]
        if priors["penetration"]:
            for b, term in enumerate(non_penetrations(model, xs, kins, cols)):
                contributions[b].append(("penetration", term))
        out = []
        for b, (x, m) in enumerate(zip(xs, members)):
            if priors["reference"] is not None:
                contributions[b].append(("reference", reference_pull(x, priors["reference"][m], cols,
                                                                     priors["reference_sigma"])))
            if priors["rest"]:
                contributions[b].append(("rest", rest_prior(model, x, cols)))
            k = cols.size
            energy, g, H, parts = 0.0, np.zeros(k), np.zeros((k, k)), {}
            for name, term in contributions[b]:
                energy += term.energy
                g += term.gradient
                H += term.hessian
                parts[name] = parts.get(name, 0.0) + term.energy
            out.append(Evaluation(energy, g, H, parts, np.concatenate(points[b]), rasters[b]))
        return out
