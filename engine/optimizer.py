"""Bound-constrained trust-region Levenberg–Marquardt (Sminchisescu & Telea 2002, section 3).

Every step solves the regularised subproblem of the paper,

    (H + λW) δx = −g,   subject to the joint limits  lower ≤ x ≤ upper,

where ``g`` and ``H`` are the gradient and the (Gauss–Newton) Hessian of the
energy at the current estimate, ``W`` a positive diagonal stabiliser and ``λ``
adapted from how well the quadratic model predicted the last step. Large ``λ``
gives short gradient-descent steps, small ``λ`` Newton steps: ``λ`` is the
inverse of a trust radius.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: What :attr:`OptimizeResult.status` can say.
STATUS = {
    "gtol": "projected gradient below gtol",
    "xtol": "step below xtol",
    "ftol": "relative energy decrease below ftol",
    "ptol": "accepted step moved no image point more than ptol (pixels)",
    "max_iterations": "iteration cap reached",
    "lam_max": "lambda grew past lam_max without an acceptable step",
    "callback": "stopped by the callback",
    "nonfinite_start": "energy, gradient or Hessian not finite at the start",
}
CONVERGED = frozenset({"gtol", "xtol", "ftol", "ptol"})

_ACCEPT = 1e-4        # a step is accepted when ratio > _ACCEPT
_LAM_MIN = 1e-7       # lambda never shrinks below this (it is relative, see minimize)
_EXTEND = 1.25        # an accepted step this much better than predicted is tried again,
_MAX_EXTENSIONS = 3   # ... up to this many times in a row
_W_FLOOR = 1e-6       # diag scaling: W_jj >= _W_FLOOR * mean |H_jj|


@dataclass
class Evaluation:
    """Energy, gradient ``(P,)`` and Hessian ``(P, P)`` at one parameter vector.

    ``terms`` holds the energy's named parts (e.g. ``{"area": .., "attraction": ..}``)
    for the history; the optimiser only uses their sum, ``energy``. ``points``,
    optional, are what the parameters move in the image (the model's projected
    nodes, ``(M, 2)`` pixels) for the ``ptol`` test of :func:`minimize`.
    ``detail`` is the caller's own, returned with the best evaluation and
    otherwise ignored (``fit_frame``: the model's rendered silhouettes).
    """

    energy: float
    gradient: np.ndarray
    hessian: np.ndarray
    terms: dict[str, float] = field(default_factory=dict)
    points: np.ndarray | None = None
    detail: Any = None


@dataclass
class OptimizeResult:
    """Outcome of :func:`minimize`.

    ``x`` is the best (last accepted) estimate, ``energy`` its energy and
    ``evaluation`` the full :class:`Evaluation` there. ``status`` is a key of
    :data:`STATUS`; ``converged`` is true for ``gtol``, ``xtol`` and ``ftol``.
    ``lam`` is the final relative damping. ``history`` has one record per trial
    step (see :func:`minimize`).
    """

    x: np.ndarray
    energy: float
    iterations: int
    converged: bool
    status: str
    lam: float
    history: list[dict]
    evaluation: Evaluation


def minimize(evaluate: Callable[[np.ndarray], Evaluation], x0, lower, upper, *,
             max_iterations: int = 50, lam0: float = 1e-3, scaling: str = "diag",
             gtol: float = 1e-8, xtol: float = 1e-10, ftol: float = 1e-12, ptol: float = 0.0,
             lam_max: float = 1e12, names=None, callback=None) -> OptimizeResult:
    """Minimise an energy within box bounds by trust-region Levenberg–Marquardt.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x) -> Evaluation`` for a float64 vector ``x`` of shape ``(P,)``;
        only ever called with ``lower <= x <= upper``. A non-finite energy at a
        trial point rejects that step.
    x0 : array_like, shape (P,)
        Start. Entries outside the bounds are clipped, with a warning naming them.
    lower, upper : array_like or float or None
        Bounds (the joint limits ``C x < 0`` of the paper), broadcast to ``(P,)``;
        ``None`` or ``±inf`` for unbounded.
    max_iterations : int
        Cap on trial steps, i.e. on calls to ``evaluate`` after the first.
    lam0 : float
        Initial damping ``λ``, relative: ``W`` is scaled so that ``λ = 1`` adds
        about the mean diagonal of ``H``.
    scaling : {"diag", "identity"}
        ``W = diag(H)`` (Marquardt; floored at ``1e-6`` times the mean diagonal
        so a zero entry cannot make the system singular) or ``W = mean(diag H) I``.
    gtol, xtol, ftol : float
        Stop when the projected gradient's largest entry is ``<= gtol``; when a
        step ``δx`` has ``|δx| <= xtol (xtol + |x|)``; when an accepted, well
        predicted (ratio > 0.25) step lowers the energy by ``<= ftol |f|``.
    ptol : float
        Stop when an accepted step moves none of the evaluations' ``points``
        by more than ``ptol`` (0 turns the test off). For an energy
        measured on pixels this is the step tolerance that means something:
        a step that moves the model by a fraction of a pixel is below what
        the image can tell.
    lam_max : float
        Stop when ``λ`` grows past this without an acceptable step.
    names : sequence of str, optional
        Parameter names, used in the warning about a clipped start.
    callback : callable, optional
        ``callback(x, record)`` after every trial step with the current
        estimate and that step's history record; returning True stops.

    Returns
    -------
    OptimizeResult
        History records hold ``iteration``, ``energy`` (current, after the
        step was accepted or rejected), ``trial_energy``, ``terms``, ``lam``
        (the damping the step was solved with), ``step_norm``, ``accepted``,
        ``ratio`` (actual / predicted decrease) and ``n_active`` (parameters
        held at a bound).

    Raises
    ------
    ValueError
        On NaN in ``x0`` or the bounds, ``lower > upper``, an unknown
        ``scaling`` or an evaluation of the wrong shape.

    Notes
    -----
    The subproblem ``(H + λW) δx = −g`` of Sminchisescu & Telea (2002, sec. 3)
    is solved by Cholesky. Joint limits are
    kept by an active set: a parameter at a bound whose gradient pushes outward
    is held fixed (dropped from the system); the others move, and the step is
    projected into the box, so every iterate is feasible. While ``H + λW`` is
    not positive definite (an exact, indefinite Hessian) or the projected step
    is not predicted to descend, ``λ`` is raised tenfold without spending an
    evaluation. The ratio ``ρ`` of
    the actual decrease to that predicted by the quadratic model,
    ``−(gᵀd + ½ dᵀHd)`` for the projected step ``d``, decides: ``ρ > 1e-4``
    accepts and scales ``λ`` by ``max(1/3, 1 − (2ρ − 1)³)`` (shrinks it for
    ``ρ > ½``); a rejection multiplies ``λ`` by ``ν`` and doubles ``ν``
    (Nielsen's rule) and halves the trust region: ``λ`` is then doubled,
    without an evaluation, until the next step is at most half as long as the
    rejected one (Moré 1978). Nielsen's rule alone spent up to six evaluations
    on nearly the same step while ``λ`` was far below ``H``'s scale.
    ``H`` is assumed symmetric.

    References
    ----------
    C. Sminchisescu and A. Telea, "Human pose estimation from silhouettes: a
    consistent approach using distance level sets", WSCG 2002, section 3.
    R. Fletcher, *Practical Methods of Optimization*, Wiley, 1987.
    H. B. Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05,
    Technical University of Denmark, 1999.
    J. J. Moré, "The Levenberg–Marquardt algorithm: implementation and theory",
    Numerical Analysis, LNM 630, Springer, 1978.
    """
    batch = None if callback is None else (lambda member, x, record: callback(x, record))
    return minimize_batch(lambda xs, members: [evaluate(x) for x in xs], [x0], lower, upper,
                          max_iterations=max_iterations, lam0=lam0, scaling=scaling, gtol=gtol, xtol=xtol,
                          ftol=ftol, ptol=ptol, lam_max=lam_max, names=names, callback=batch)[0]


class _Descent:
    """One member's LM state (estimate, damping, trust radius, history) and what it does with a trial."""

    def __init__(self, x, ev: Evaluation, lam0: float):
        self.x, self.ev, self.lam, self.nu = x, ev, float(lam0), 2.0
        self.radius = np.inf   # after a rejection: the longest next step (half the rejected one)
        self.history: list[dict] = []
        self.extend, self.streak = None, 0   # the last step, to try again when it did better than predicted
        self.status = None if _finite(ev) else "nonfinite_start"

    def take(self, trial_x, predicted, free, trial: Evaluation, ftol, ptol):
        """Accept or reject the trial (``predicted`` None: an extension); returns the history record
        and the stop it calls for (``ptol``, ``ftol`` or None)."""
        x, ev = self.x, self.ev
        record = {"iteration": len(self.history) + 1, "lam": self.lam, "trial_energy": float(trial.energy),
                  "step_norm": float(np.linalg.norm(trial_x - x)), "n_active": int(x.size - free.sum())}
        if predicted is None:
            accepted = _finite(trial) and trial.energy < ev.energy
            record.update(accepted=bool(accepted), ratio=float("nan"), extension=True)
            self.streak += 1
            self.extend = trial_x - x if accepted and self.streak < _MAX_EXTENSIONS else None
            stop = "ptol" if accepted and _moved(ev, trial) <= ptol else None
        else:
            ratio = (ev.energy - trial.energy) / predicted if _finite(trial) else -np.inf
            accepted = ratio > _ACCEPT
            stop = None
            if accepted and _moved(ev, trial) <= ptol:
                stop = "ptol"
            elif accepted and ratio > 0.25 and ev.energy - trial.energy <= ftol * abs(ev.energy):
                stop = "ftol"
            record.update(accepted=bool(accepted), ratio=float(ratio), extension=False)
            if accepted:
                # The model underestimated the decrease (residuals that vanish rather
                # than shrink, e.g. pixels becoming covered): try the step once more.
                self.extend = trial_x - x if ratio > _EXTEND and not stop else None
                self.streak = 0
                self.lam = max(self.lam * max(1 / 3, 1 - (2 * ratio - 1) ** 3), _LAM_MIN)
                self.radius, self.nu = np.inf, 2.0
            else:
                self.radius = 0.5 * record["step_norm"]
                self.lam, self.nu = self.lam * self.nu, self.nu * 2
        if accepted:
            self.x, self.ev = trial_x, trial
        record.update(energy=float(self.ev.energy), terms=dict(self.ev.terms))
        self.history.append(record)
        return record, stop

    def result(self) -> OptimizeResult:
        return OptimizeResult(self.x, float(self.ev.energy), len(self.history), self.status in CONVERGED,
                              self.status, self.lam, self.history, self.ev)


def minimize_batch(evaluate: Callable[[list], list], x0, lower, upper, *, max_iterations: int = 50,
                   lam0: float = 1e-3, scaling: str = "diag", gtol: float = 1e-8, xtol: float = 1e-10,
                   ftol: float = 1e-12, ptol: float = 0.0, lam_max: float = 1e12, names=None,
                   callback=None) -> list[OptimizeResult]:
    """:func:`minimize` from B starts ``x0`` (B, P) at once, within the same bounds.

    ``evaluate(xs, members) -> list[Evaluation]`` evaluates a list of parameter
    vectors, of the members (indices into ``x0``) ``members``, together (one
    batched evaluation of the energy per step). Each member is
    its own trust-region LM, with its own ``λ``, active set and stopping; one
    that stops leaves the batch, so every call of ``evaluate`` gets the trial
    points of the members still running. The damped systems of a step are
    solved together (stacked Cholesky). ``callback(member, x, record)``
    returning True stops that member. A member's result is the same as
    :func:`minimize` from its start.
    """
    if scaling not in ("diag", "identity"):
        raise ValueError(f"scaling must be 'diag' or 'identity', got {scaling!r}")
    starts = np.asarray(x0, dtype=np.float64)
    if starts.ndim != 2:
        raise ValueError(f"x0 must be a list of vectors (B, P), got shape {starts.shape}")
    if starts.shape[0] == 0:
        return []
    clipped = [_start(x, lower, upper, names) for x in starts]
    lower, upper = clipped[0][1], clipped[0][2]
    xs = [c[0] for c in clipped]
    first = evaluate([x.copy() for x in xs], list(range(len(xs))))
    runs = [_Descent(x, _checked(ev, x.size), lam0) for x, ev in zip(xs, first)]
    while True:
        trials, steps = [], []   # (member, trial x, predicted or None for an extension, free)
        for m, run in enumerate(runs):
            if run.status is not None:
                continue
            free = _free(run.x, run.ev.gradient, lower, upper)
            if np.max(np.abs(run.ev.gradient[free]), initial=0.0) <= gtol:
                run.status = "gtol"
            elif len(run.history) >= max_iterations:
                run.status = "max_iterations"
            elif run.extend is not None:
                trials.append((m, np.clip(run.x + run.extend, lower, upper), None, free))
            else:
                steps.append((m, free))
        solved = _steps([(runs[m].ev, runs[m].x, free, runs[m].lam, runs[m].radius) for m, free in steps],
                        lower, upper, scaling, lam_max, xtol)
        for (m, free), (trial_x, predicted, lam, stop) in zip(steps, solved):
            runs[m].lam = lam
            if stop:
                runs[m].status = stop
            else:
                trials.append((m, trial_x, predicted, free))
        if not trials:
            break
        evaluations = evaluate([t[1].copy() for t in trials], [t[0] for t in trials])
        for (m, trial_x, predicted, free), trial in zip(trials, evaluations):
            run = runs[m]
            record, stop = run.take(trial_x, predicted, free, _checked(trial, trial_x.size), ftol, ptol)
            if callback is not None and callback(m, run.x.copy(), record):
                run.status = "callback"
            elif stop:
                run.status = stop
            elif run.lam > lam_max:
                run.status = "lam_max"
    return [run.result() for run in runs]


def _start(x0, lower, upper, names):
    """Check ``x0`` and the bounds; clip ``x0`` into the box with a warning."""
    x = np.array(x0, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"x0 must be a vector (P,), got shape {x.shape}")
    if np.isnan(x).any():
        raise ValueError(f"x0 contains NaN at indices {np.flatnonzero(np.isnan(x)).tolist()}")
    lower = np.broadcast_to(-np.inf if lower is None else np.asarray(lower, np.float64), x.shape)
    upper = np.broadcast_to(np.inf if upper is None else np.asarray(upper, np.float64), x.shape)
    if np.isnan(lower).any() or np.isnan(upper).any():
        raise ValueError("bounds contain NaN")
    if (lower > upper).any():
        raise ValueError(f"lower > upper at indices {np.flatnonzero(lower > upper).tolist()}")
    outside = np.flatnonzero((x < lower) | (x > upper))
    if outside.size:
        label = [names[i] if names is not None else f"x[{i}]" for i in outside]
        warnings.warn(f"start outside the bounds, clipped: {', '.join(label)}", stacklevel=3)
    return np.clip(x, lower, upper), lower, upper


def _checked(ev: Evaluation, n: int) -> Evaluation:
    """Coerce an evaluation to float64 arrays and check its shapes."""
    g = np.asarray(ev.gradient, dtype=np.float64)
    h = np.asarray(ev.hessian, dtype=np.float64)
    if g.shape != (n,) or h.shape != (n, n):
        raise ValueError(f"evaluate must return gradient ({n},) and hessian ({n}, {n}), "
                         f"got {g.shape} and {h.shape}")
    points = None if ev.points is None else np.asarray(ev.points, dtype=np.float64)
    return Evaluation(float(ev.energy), g, h, dict(ev.terms), points, ev.detail)


def _finite(ev: Evaluation) -> bool:
    return bool(np.isfinite(ev.energy) and np.isfinite(ev.gradient).all()
                and np.isfinite(ev.hessian).all())


def _moved(old: Evaluation, new: Evaluation) -> float:
    """The largest displacement of the evaluations' points (inf when either has none)."""
    if old.points is None or new.points is None or old.points.shape != new.points.shape:
        return np.inf
    d = (new.points - old.points).reshape(-1, old.points.shape[-1])
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d), initial=0.0)))


def _free(x, g, lower, upper) -> np.ndarray:
    """Parameters that may move: not at a bound with the gradient pushing outward."""
    return ~(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))


def _cholesky_solve(A, b):
    """x with A x = b for a stack of symmetric matrices A (M, k, k), by Cholesky, and which were
    positive definite (M,) bool (x is 0 for the others)."""
    M, k = b.shape
    ok = np.ones(M, bool)
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:                  # some are not: factor them one by one
        L = np.zeros_like(A)
        for m in range(M):
            try:
                L[m] = np.linalg.cholesky(A[m])
            except np.linalg.LinAlgError:
                ok[m], L[m] = False, np.eye(k)
    ok &= np.isfinite(L).all(axis=(1, 2))
    L[~ok] = np.eye(k)
    y = np.linalg.solve(L, b[..., None])
    x = np.linalg.solve(np.swapaxes(L, 1, 2), y)[..., 0]
    x[~ok] = 0.0
    return x, ok


def _bounded_steps(H, G, w, lam, x, free, lower, upper):
    """δ solving ``(H + λW) δ = −g`` on the free parameters, kept in the box, for a stack of members.

    Parameters that the step would push through a bound are held at it and the
    others re-solved, ``(H_mm + λW_m) δ_m = −(g_m + H_mb δ_b)``, up to three
    times; what still overshoots is then clipped. The held parameters' rows
    and columns of every member's system are those of the identity (their δ
    solves to 0 and is set), so that the systems stack. Returns δ (M, k) and
    which members' damped systems were positive definite (M,).
    """
    move = free.copy()
    d = np.zeros_like(x)
    ok = np.ones(len(x), bool)
    eye = np.eye(x.shape[1], dtype=bool)
    for _ in range(3):
        held = ~move
        rhs = np.where(move, -(G + np.matmul(H, np.where(held, d, 0.0)[..., None])[..., 0]), 0.0)
        A = np.where(move[:, :, None] & move[:, None, :], H, 0.0)
        A[:, eye] += np.where(move, lam[:, None] * w, 1.0)
        step, solved = _cholesky_solve(A, rhs)
        ok &= solved
        d = np.where(move, step, d)
        target = np.clip(x + d, lower, upper)
        hit = move & (target != x + d)
        d = target - x
        if not hit.any():
            break
        move &= ~hit
    return d, ok


def _steps(members, lower, upper, scaling, lam_max, xtol):
    """Per member ``(ev, x, free, λ, radius)``: solve ``(H + λW) δ = −g`` on the free parameters and
    project ``x + δ`` into the box, all members' systems together.

    ``λ`` is raised tenfold while ``H + λW`` is not positive definite or the
    projected step is not predicted to lower the energy (projection can spoil
    a Newton-like step; a larger ``λ`` turns it towards the projected
    gradient, which always descends), and doubled while the step is longer
    than ``radius`` (the trust region after a rejection). Returns per member
    ``(trial, predicted, λ, None)``, or ``(None, None, λ, stop)`` with ``stop``
    ``"xtol"`` or ``"lam_max"``.
    """
    out = [None] * len(members)
    if not members:
        return out
    H = np.stack([ev.hessian for ev, *_ in members])
    G = np.stack([ev.gradient for ev, *_ in members])
    x = np.stack([m[1] for m in members])
    free = np.stack([m[2] for m in members])
    lam = np.array([m[3] for m in members], dtype=np.float64)
    radius = np.array([m[4] for m in members], dtype=np.float64)
    diag = np.diagonal(H, axis1=1, axis2=2)
    mean = np.array([np.mean(np.abs(dg[f])) if f.any() else 1.0 for dg, f in zip(diag, free)])
    mean[~(mean > 0)] = 1.0
    w = np.maximum(diag, _W_FLOOR * mean[:, None]) if scaling == "diag" else np.repeat(mean[:, None], x.shape[1], 1)
    xnorm = np.linalg.norm(x, axis=1)
    pending = np.flatnonzero(lam <= lam_max)
    for m in np.flatnonzero(lam > lam_max):
        out[m] = (None, None, lam[m], "lam_max")
    while pending.size:
        p = pending
        d, ok = _bounded_steps(H[p], G[p], w[p], lam[p], x[p], free[p], lower, upper)
        again = []
        for i, m in enumerate(p):
            if ok[i]:
                if np.linalg.norm(d[i]) <= xtol * (xtol + xnorm[m]):
                    out[m] = (None, None, lam[m], "xtol")
                    continue
                predicted = -(G[m] @ d[i] + 0.5 * d[i] @ H[m] @ d[i])
                if predicted > 0 and np.linalg.norm(d[i]) <= radius[m]:   # x + d may round past a bound
                    out[m] = (np.clip(x[m] + d[i], lower, upper), predicted, lam[m], None)
                    continue
            too_long = ok[i] and predicted > 0     # descends, but past the trust region: halve it
            lam[m] *= 2.0 if too_long else 10.0
            if lam[m] > lam_max:
                out[m] = (None, None, lam[m], "lam_max")
            else:
                again.append(m)
        pending = np.array(again, dtype=int)
    return out
