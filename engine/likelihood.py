"""Silhouette likelihood terms (paper section 4) with their gradients and Hessians.

Every term is a function ``term(view, obs, sigma) -> Term`` of

* an :class:`~.observation.Observation`: one camera's silhouette and the fields built from it
  once per frame (its area, its fast-marching distance field D, ...), and
* a :class:`ModelView`: the model seen by that camera at the current parameters
  (node image points r_i and Jacobians J_i, the z-buffer, node and triangle
  visibility),

and returns its energy with the gradient and (Gauss–Newton) Hessian over the
estimated parameters. Each term is scaled by ``1/(2σ²)`` with its own σ.
:func:`evaluate` computes several terms at once, with one kernel launch for
all the sums they need through the node Jacobians; :func:`evaluate_batch`
does so for the views of B poses, or of B poses in several cameras
(:func:`view_models`: one launch per stage for all of them; each camera's
fields sampled at the nodes of every pose it sees in one launch).

How a term is written
---------------------
Read this before the first term: each term is a *generator* of steps
(:func:`_term`). It computes what it can alone (samples of D, the visible
area), then ``yield``s once the rows ``(nodes, b, r)`` whose sums through the
node Jacobians it needs, g = Σ r_m b_mᵀJ_m and H = Σ J_mᵀb_m b_mᵀJ_m, and is
sent those sums back (``g, H = yield rows``); it then returns its
:class:`Term`. :func:`evaluate` (and :func:`evaluate_batch`) start every
term of every view, gather all their rows, sum them in one
:func:`~silpose.kernels.wrench_blocks` launch and send each term its own, so
several terms cost one launch. A term that needs no sums returns without
yielding. Calling a term function runs it alone the same way.

Terms (``TERMS``):

``area``
    eq. 2–8: the visible triangles' area S_a against the silhouette area S_g.
``attraction``
    eq. 9–13: D sampled at the visible nodes.
``inside``
    Deutscher, Blake & Reid (CVPR 2000), the baseline the paper argues
    against: how much of the model lies inside the silhouette, Σ (1 − S̃(r_i))²
    with S̃ the silhouette blurred for continuity. It never asks that the
    silhouette be explained.
``explanation``
    ours, beyond the paper: every silhouette pixel that the model does not
    cover is pulled to by its nearest model node, so the silhouette is
    explained point by point, not only by its total area.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import wraps

import numpy as np

from silpose.kernels import Raster, Visibility, accumulate, nearest_points_batch, visible_area

from .body import BodyModel
from .camera import Camera
from .jacobian import NodeJacobian, normal_equations, vjp_rows
from .observation import Field, Observation
from .projection import ModelProjection, project_models
from .render import rasterize_nodes

#: Default σ of each term: area relative to S_g; attraction and explanation in
#: pixels; inside in silhouette units (0..1).
SIGMA = {"area": 0.05, "attraction": 1.0, "inside": 0.3, "explanation": 1.0}

#: Exponent of D in the attraction term (1: the paper's eq. 10).
ATTRACTION_POWER = 2

#: Distance (pixels, in the view's ``pixel_scale``) beyond which a silhouette pixel's pull in the
#: explanation term stops growing (Huber's loss): a speck of foreground or a ball beside the body
#: pulls no harder than a missed limb of its size.
EXPLANATION_HUBER = 10.0

#: Front faces (counter-clockwise seen from outside) project clockwise in an
#: image with y down, so eq. 2's shoelace is negative for them; this flips it.
FRONT = -1.0

@dataclass(frozen=True)
class Term:
    energy: float
    gradient: np.ndarray
    hessian: np.ndarray

    @staticmethod
    def zero(k: int) -> "Term":
        return Term(0.0, np.zeros(k), np.zeros((k, k)))


@dataclass
class ModelView:
    """The model seen by one camera at one parameter vector (one member of a batch of them)."""

    projection: ModelProjection
    raster: Raster
    triangles: np.ndarray
    batch: "_Batch"                     # what is computed for all members of the batch at once
    member: int = 0
    n_columns: int = field(init=False)

    def __post_init__(self):
        self.n_columns = self.projection.columns.size

    @property
    def J(self) -> NodeJacobian:
        return self.projection.jacobian

    @property
    def visibility(self) -> Visibility:
        """The visible nodes and triangles and their area (paper 4.1), found for every member of
        the batch at the first member's request: only the area term asks."""
        return self.batch.visibility()[self.member]

    def sample(self, field: Field, hessian: bool = False):
        """``field`` at the nodes in front of the camera where it is not zero (sampled for every member
        of the batch seen by this camera at once): ``(nodes, value, grad, hess)``, ``hess`` None unless asked."""
        return self.batch.sample(field, hessian, self.member)[self.member]

    def nearest(self, pixels, max_pixels: int):
        """The image ``pixels`` (M, 2) the model does not cover, at most about ``max_pixels`` of them
        (every ``stride``-th), and the node in front of the camera nearest each (for every member of
        the batch seen by this camera at once): ``(nodes, missed, stride)``."""
        return self.batch.nearest(pixels, max_pixels, self.member)[self.member]


class _Batch:
    """What the terms need of every member of a batch of views, computed at the first member's
    request for all the members seen by the same camera (which share its silhouette's fields):
    fields sampled at the in-front nodes (one launch per field), the nodes nearest the pixels the
    model misses (one launch for every camera whose pixels it knows)."""

    def __init__(self, model: BodyModel, xy, depth, front, rasters, seen_by, near: float):
        self.model, self.depth, self.near = model, depth, near
        self.xy, self.front, self.rasters = xy, front, rasters   # (B, N, 2) image points, (B, N) in front
        self.seen_by = seen_by                                   # (B,) which camera sees each member
        self.pixels = {}      # camera → its silhouette's pixels, where known (:func:`evaluate_batch`)
        self._done = {}

    def visibility(self) -> list[Visibility]:
        """Every member's :func:`~silpose.kernels.visible_area`, in one launch."""
        if "visibility" not in self._done:
            model = self.model
            self._done["visibility"] = visible_area(self.rasters, self.xy, self.depth, model.triangles,
                                                    incident=model.incidence, near=self.near)
        return self._done["visibility"]

    def _members(self, member: int) -> np.ndarray:
        return np.flatnonzero(self.seen_by == self.seen_by[member])

    def sample(self, field: Field, hessian: bool, member: int):
        """Per member of ``member``'s camera ``(nodes, value, grad, hess)``: the in-front nodes where ``field``
        is not zero (for D, those outside the silhouette; the others add nothing to a term), and the
        samples there (a dict by member)."""
        key = ("sample", id(field), hessian, self.seen_by[member])
        if key not in self._done:
            members = self._members(member)
            n = self.front.shape[1]
            front = self.front[members].ravel()
            at = np.arange(front.size) if front.all() else np.flatnonzero(front)   # k N + node, ascending
            # np.take: on rows of (M, 2) arrays 4-5x faster than indexing with an array
            xy = self.xy[members].reshape(-1, 2) if members.size < len(self.xy) else self.xy.reshape(-1, 2)
            value, grad, hess = field.sample(np.take(xy, at, axis=0), hessian=hessian, scratch=True)
            keep = np.flatnonzero(value)
            at = at[keep]
            cut = np.searchsorted(at, n * np.arange(1, members.size))
            nodes = np.split(at, cut)
            value, grad = np.split(value[keep], cut), np.split(np.take(grad, keep, axis=0), cut)
            hess = np.split(np.take(hess, keep, axis=0), cut) if hessian else [None] * members.size
            self._done[key] = (field, {m: (i - k * n, v, g, h) for k, (m, i, v, g, h)
                                       in enumerate(zip(members, nodes, value, grad, hess))})
        return self._done[key][1]

    def nearest(self, pixels, max_pixels: int, member: int):
        """Per member of ``member``'s camera ``(nodes, missed, stride)`` of :meth:`ModelView.nearest`
        (``nodes`` None where no pixel is missed or no node is in front; a dict by member). Answered in
        one launch with every other camera whose pixels :attr:`pixels` knows."""
        camera = self.seen_by[member]
        key = ("nearest", id(pixels), max_pixels, camera)
        if key not in self._done:
            cameras = {camera: pixels, **{c: p for c, p in self.pixels.items() if c != camera
                                          and ("nearest", id(p), max_pixels, c) not in self._done}}
            out, asked = {}, []
            for m in np.flatnonzero(np.isin(self.seen_by, list(cameras))):
                seen = cameras[self.seen_by[m]]
                missed = seen[~self.rasters[m].covers(seen[:, 0], seen[:, 1])]
                nodes = np.flatnonzero(self.front[m])
                stride = max(1, int(np.ceil(len(missed) / max_pixels)))
                out[m] = (nodes, missed[::stride], stride)
                if missed.size and nodes.size:
                    asked.append(m)
            answers = nearest_points_batch([np.take(self.xy[m], out[m][0], axis=0) for m in asked],
                                           [out[m][1] for m in asked]) if asked else []
            for m, (index, _) in zip(asked, answers):
                out[m] = (out[m][0][index], out[m][1], out[m][2])
            answered = set(asked)
            for c, seen in cameras.items():
                self._done[("nearest", id(seen), max_pixels, c)] = (seen, {
                    m: o if m in answered else (None, *o[1:]) for m, o in out.items() if self.seen_by[m] == c})
        return self._done[key][1]


def view_model(model: BodyModel, params, camera: Camera, columns=None, kinematics=None) -> ModelView:
    """Project, rasterise and find what is visible (paper 4.1: frame and z buffers)."""
    return view_models(model, [params], camera, columns, None if kinematics is None else [kinematics])[0]


def view_models(model: BodyModel, params, camera, columns=None, kinematics=None) -> list[ModelView]:
    """:func:`view_model` for B parameter vectors (B, P): one launch per stage for all of them.

    ``camera`` is one :class:`Camera`, or a list of B, one per member, of one image size and near
    plane (the views of a scene, each pose once per camera): the members seen by one camera
    share the sampling of its fields.
    """
    cams = list(camera) if isinstance(camera, (list, tuple)) else [camera]
    first = cams[0]
    if any(c.shape != first.shape or c.near != first.near for c in cams):
        raise ValueError("the cameras of one batch must share their image size and near plane")
    projections = project_models(model, params, camera, columns=columns, kinematics=kinematics)
    xy = np.stack([p.xy for p in projections])
    depth = np.stack([p.depth for p in projections])
    rasters = rasterize_nodes(model, xy, depth, first)
    first_seen = {id(c): k for k, c in reversed(list(enumerate(cams)))}
    seen_by = np.array([first_seen[id(c)] for c in cams] if len(cams) > 1 else [0] * len(projections))
    batch = _Batch(model, xy, depth, np.stack([p.in_front for p in projections]), rasters, seen_by, first.near)
    return [ModelView(p, r, model.triangles, batch, b) for b, (p, r) in enumerate(zip(projections, rasters))]


def _scale(sigma: float) -> float:
    return 1.0 / (2.0 * sigma * sigma)


def _run(views, steps) -> list[list[Term]]:
    """Run terms written as steps (:func:`_term`), per view its list of steps: all their rows,
    of every view, go through one kernel launch."""
    terms, pending = [[None] * len(s) for s in steps], []
    for v, view_steps in enumerate(steps):
        for i, step in enumerate(view_steps):
            try:
                pending.append((v, i, step, next(step)))
            except StopIteration as done:       # a term that needs no sums through J
                terms[v][i] = done.value
    requests = {}
    for v, _, _, rows in pending:
        requests.setdefault(v, []).append(rows)
    order = list(requests)
    sums = dict(zip(order, normal_equations([(views[v].J, requests[v]) for v in order])))
    for v, i, step, _ in pending:
        try:
            step.send(sums[v].pop(0))
        except StopIteration as done:
            terms[v][i] = done.value
    return terms


def _term(steps):
    """A likelihood term from its steps, a generator that yields (at most once) the rows
    ``(nodes, b, r)`` whose sums g = Σ r_m b_mᵀJ_m, H = Σ J_mᵀb_m b_mᵀJ_m it needs
    (:meth:`~silpose.engine.jacobian.NodeJacobian.normal_equations`), receives them
    and returns its :class:`Term`. The function returned runs the term alone;
    :func:`evaluate` runs several with their rows in one launch."""
    @wraps(steps)
    def term(view: ModelView, obs: Observation, sigma: float, **options) -> Term:
        return _run([view], [[steps(view, obs, sigma, **options)]])[0][0]

    term.steps = steps
    return term


def evaluate(view: ModelView, obs: Observation, terms: dict) -> dict[str, Term]:
    """Several terms at once, ``{name: (sigma, options)}`` of :data:`TERMS`, one kernel launch for their sums."""
    return evaluate_batch([view], obs, terms)[0]


def evaluate_batch(views, obs, terms: dict) -> list[dict[str, Term]]:
    """:func:`evaluate` for the views of a batch (:func:`view_models`): one launch for all their sums.

    ``obs`` is one :class:`Observation` for all, or one per view (that view's camera's).
    """
    names = list(terms)
    observations = list(obs) if isinstance(obs, (list, tuple)) else [obs] * len(views)
    if "explanation" in terms:                  # every camera's pixels: their nearest nodes in one launch
        for view, o in zip(views, observations):
            view.batch.pixels.setdefault(view.batch.seen_by[view.member], o.pixels)
    steps = [[TERMS[name].steps(view, o, sigma, **options) for name, (sigma, options) in terms.items()]
             for view, o in zip(views, observations)]
    return [dict(zip(names, t)) for t in _run(views, steps)]


# ----------------------------------------------------------------------------- area
def model_area(view: ModelView) -> float:
    """S_a of eq. 2: the summed area of the visible triangles, in pixels."""
    return FRONT * view.visibility.area


def area_second_order(view: ModelView) -> np.ndarray:
    """Σ_t ∂²S_t/∂x² of eq. 8 (through the J_i only; the shoelace is bilinear in x and y)."""
    tris = view.triangles[view.visibility.triangles]
    Jt = view.J.dense[tris]                                    # (T, 3, 2, K)
    Jx, Jy = Jt[:, :, 0], Jt[:, :, 1]
    Cy = np.roll(Jy, -1, 1) - np.roll(Jy, -2, 1)
    k = view.n_columns
    A = Jx.reshape(-1, k).T @ Cy.reshape(-1, k)
    return FRONT * 0.5 * (A + A.T)


@_term
def area(view: ModelView, obs: Observation, sigma: float, *, measure: str = "pixels",
         second_order: bool = False) -> Term:
    """e_a = (1/2σ²) ((S_a − S_g)/S_g)², eq. 3, with g of eq. 4–6 and H of eq. 7 (+ eq. 8).

    The mismatch is relative to S_g so that σ means the same at any image
    size (σ = 0.05: a 5 % mismatch costs ½). The Gauss–Newton Hessian is the
    outer product of the total area gradient (eq. 7 written for the sum).

    ``measure`` says how S_a is valued. ``"triangles"`` is eq. 2: the visible
    triangles' summed area, smooth in x between visibility changes but biased
    low, since the all-vertices-visible rule drops every triangle cut by an
    occlusion boundary (about −4 % on the default body), which moves the
    minimum off the true pose. ``"pixels"`` (default) takes the value from
    the z-buffer's pixel count, the same measure as S_g and exact under
    occlusion; it is piecewise constant (1-pixel steps), so the gradient and
    Hessian stay those of eq. 4–7.
    """
    if measure == "pixels":
        s_a = float(view.raster.covered)
    elif measure == "triangles":
        s_a = model_area(view)
    else:
        raise ValueError(f"area measure must be 'pixels' or 'triangles', got {measure!r}")
    w = _scale(sigma) / obs.area**2
    r = s_a - obs.area
    # dS_a/dx, eq. 5–6: Σ_i (∂S_a/∂r_i) J_i, over the visible region's boundary nodes (elsewhere 0)
    dS = FRONT * (yield vjp_rows(view.visibility.gradient))[0]
    H = 2 * w * np.outer(dS, dS)
    if second_order:
        H += 2 * w * r * area_second_order(view)
    return Term(w * r * r, 2 * w * r * dS, H)


# ----------------------------------------------------------------------------- attraction
def _psd(M: np.ndarray) -> np.ndarray:
    """Per-point 2×2 symmetric matrices with negative eigenvalues clamped to 0."""
    a, b, c = M[:, 0, 0], 0.5 * (M[:, 0, 1] + M[:, 1, 0]), M[:, 1, 1]
    mean, diff = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    l1, l2 = mean + diff, mean - diff
    theta = 0.5 * np.arctan2(2 * b, a - c)
    u = np.stack([np.cos(theta), np.sin(theta)], 1)
    v = np.stack([-np.sin(theta), np.cos(theta)], 1)
    return (np.maximum(l1, 0)[:, None, None] * u[:, :, None] * u[:, None, :]
            + np.maximum(l2, 0)[:, None, None] * v[:, :, None] * v[:, None, :])


def _sampled(view: ModelView, field: Field, hessian: bool = False):
    """``field`` and its derivatives at the nodes in front of the camera where it is non-zero.

    Returns (nodes, value, grad, hess, w0) (hess None unless asked) with w0 = 1/N, N all the model's nodes
    (a constant, so that σ does not depend on the mesh resolution); None when no
    node is in front. Nodes where the field vanishes (inside the silhouette, for
    D) add nothing to a term or its derivatives and are dropped.
    """
    if not view.projection.in_front.any():
        return None
    return (*view.sample(field, hessian), 1.0 / view.projection.in_front.size)


def _squared(view: ModelView, field: Field, sigma: float) -> Term:
    """(1/2σ²)(1/N) Σ_i f(r_i)² with its Gauss–Newton gradient and Hessian.

    One residual row per node: df/dx = ∇fᵀ J_i.
    """
    sampled = _sampled(view, field)
    if sampled is None:
        return Term.zero(view.n_columns)
    nodes, value, grad, _, w0 = sampled
    w = _scale(sigma) * w0
    g, H = yield nodes, grad, value
    return Term(w * float((value**2).sum()), 2 * w * g, 2 * w * H)


@_term
def attraction(view: ModelView, obs: Observation, sigma: float, *, power: int = ATTRACTION_POWER) -> Term:
    """e_s = (1/2σ²) (1/N) Σ_i (D(r_i)/s)^p, eq. 9–10, with g of eq. 12 and H of eq. 13.

    s is the observation's ``pixel_scale`` (1: D in pixels, as the paper has it).

    ``power=1`` is the paper's e_si = D(r_i), with H = Σ Jᵀ ∂²D/∂r² J (eq. 13);
    ``power=2`` (default) squares it and takes the Gauss–Newton Hessian
    2 Σ Jᵀ∇D∇DᵀJ, which has curvature along every node's pull and converges
    in far fewer steps. The sum runs over all N nodes in front of the camera,
    as eq. 9 writes it, not only the visible ones of eq. 12–13: an occluded
    node must project inside the silhouette too, and leaving visibility out
    keeps the energy continuous in x. For ``power=1``, ∂²D/∂r² comes from the
    sampler's C¹ bicubic; its negative curvature (along ridges of D) is clamped
    so that H stays positive semi-definite.
    """
    if power == 2:
        return (yield from _squared(view, obs.distance, sigma * obs.pixel_scale))
    if power != 1:
        raise ValueError(f"attraction power must be 1 or 2, got {power}")
    sampled = _sampled(view, obs.distance, hessian=True)
    if sampled is None:
        return Term.zero(view.n_columns)
    nodes, value, grad, hess, w0 = sampled
    w = _scale(sigma) * w0 / obs.pixel_scale
    g, H = accumulate(view.J.dense[nodes], grad, _psd(hess))
    return Term(w * float(value.sum()), w * g, w * H)


# ----------------------------------------------------------------------------- inside
@_term
def inside(view: ModelView, obs: Observation, sigma: float) -> Term:
    """Deutscher et al. 2000: (1/2σ²) (1/N) Σ_i (1 − S̃(r_i))² over the nodes, Gauss–Newton H."""
    return (yield from _squared(view, obs.outside, sigma))


# ----------------------------------------------------------------------------- explanation
@_term
def explanation(view: ModelView, obs: Observation, sigma: float, *, max_pixels: int = 4000,
                huber: float | None = EXPLANATION_HUBER) -> Term:
    """Ours: (1/2σ²) (1/S_g) Σ_b ρ(|r_n(b) − b|/s) over silhouette pixels b the model misses.

    s is the observation's ``pixel_scale``; ρ is Huber's loss, u² up to ``huber`` and
    2·huber·u − huber² beyond (``huber=None``: u² everywhere). Beyond it a pixel's pull is
    constant, so foreground that is not the person (specks, a ball beside the body) counts by
    its area, not by the square of its distance.

    n(b) is the model node in front of the camera nearest to b (exact, sub-pixel:
    :func:`~silpose.kernels.nearest_points_batch` over the nodes' image points; among
    equidistant nodes the lowest-numbered). The gradient moves the model's visible
    boundary towards the unexplained silhouette; Gauss–Newton H = Σ w_b J_nᵀ J_n with
    Huber's weights w_b = min(1, huber/u) (iteratively reweighted least squares).
    At most ``max_pixels`` pixels are used (a regular subsample, reweighted).
    """
    node, missed, stride = view.nearest(obs.pixels, max_pixels)
    if node is None:
        return Term.zero(view.n_columns)
    r = view.projection.xy[node] - missed                         # (M, 2) residual vectors
    u = np.hypot(r[:, 0], r[:, 1]) / obs.pixel_scale
    if huber is None:
        weight, rho = np.ones(u.shape), u * u
    else:
        weight, rho = huber / np.maximum(u, huber), np.where(u > huber, 2 * huber * u - huber**2, u * u)
    root = np.repeat(np.sqrt(weight), 2)
    g, H = yield (np.repeat(node, 2), np.tile(np.eye(2), (node.size, 1)) * root[:, None],
                  r.ravel() * root)                                # rows x, y per pixel, weighted
    w = _scale(sigma) * stride / obs.area
    s2 = obs.pixel_scale**2
    return Term(w * float(rho.sum()), 2 * w * g / s2, 2 * w * H / s2)


TERMS = {"area": area, "attraction": attraction, "inside": inside, "explanation": explanation}


def check_terms(terms) -> tuple[str, ...]:
    terms = (terms,) if isinstance(terms, str) else tuple(terms)
    unknown = [t for t in terms if t not in TERMS]
    if unknown or not terms:
        raise ValueError(f"unknown likelihood term(s) {unknown or terms}; choose from {sorted(TERMS)}")
    return terms


#: Calibrated views from which the views themselves fix the body's depth and which way it faces: fewer
#: may all look along one line (two at opposite corners see nearly the same outline, mirrored).
SURROUNDING_VIEWS = 3


def default_terms(views: int) -> tuple[str, ...]:
    """The terms a tracker fits with in ``views`` calibrated views.

    In fewer than :data:`SURROUNDING_VIEWS` (three): the paper's area and attraction with our
    explanation. There the area fixes the body's distance along the camera rays (1-view mocap,
    eight clips: 292 mm on average with it, 341 without; two views at opposite corners, six clips:
    127 with it, 145 without). In three or more, the views fix it, and the area, one count of pixels,
    only pulls the limbs out of self-occlusion to match the extraction's errors (extra highlights,
    missing shaded sides): fits from the true pose on the tracker's 4-view silhouettes end 32 mm
    off with it and 23 without (punch), and 4-view mocap over four subjects is 43.7 mm with it,
    38.3 without (docs/BENCHMARKS.md).

    Examples
    --------
    >>> default_terms(2), default_terms(4)
    (('area', 'attraction', 'explanation'), ('attraction', 'explanation'))
    """
    return ("area", "attraction", "explanation") if views < SURROUNDING_VIEWS else ("attraction", "explanation")
