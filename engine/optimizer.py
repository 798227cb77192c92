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
from scipy.linalg import LinAlgError, lapack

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
    (Nielsen's rule). ``H`` is assumed symmetric.

    References
    ----------
    C. Sminchisescu and A. Telea, "Human pose estimation from silhouettes: a
    consistent approach using distance level sets", WSCG 2002, section 3.
    R. Fletcher, *Practical Methods of Optimization*, Wiley, 1987.
    H. B. Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05,
    Technical University of Denmark, 1999.
    """
    if scaling not in ("diag", "identity"):
        raise ValueError(f"scaling must be 'diag' or 'identity', got {scaling!r}")
    x, lower, upper = _start(x0, lower, upper, names)
    ev = _checked(evaluate(x.copy()), x.size)
    lam, nu = float(lam0), 2.0
    history: list[dict] = []
    if not _finite(ev):
        return OptimizeResult(x, ev.energy, 0, False, "nonfinite_start", lam, history, ev)
    extend, streak = None, 0  # the last step, to try again when it did better than predicted
    while True:
        free = _free(x, ev.gradient, lower, upper)
        if np.max(np.abs(ev.gradient[free]), initial=0.0) <= gtol:
            status = "gtol"
            break
        if len(history) >= max_iterations:
            status = "max_iterations"
            break
        if extend is not None:
            trial_x = np.clip(x + extend, lower, upper)
            trial = _checked(evaluate(trial_x.copy()), x.size)
            accepted = _finite(trial) and trial.energy < ev.energy
            record = {"iteration": len(history) + 1, "lam": lam, "trial_energy": float(trial.energy),
                      "step_norm": float(np.linalg.norm(trial_x - x)), "accepted": bool(accepted),
                      "ratio": float("nan"), "n_active": int(x.size - free.sum()), "extension": True}
            streak += 1
            extend = trial_x - x if accepted and streak < _MAX_EXTENSIONS else None
            stop = "ptol" if accepted and _moved(ev, trial) <= ptol else None
            if accepted:
                x, ev = trial_x, trial
        else:
            trial_x, predicted, lam, stop = _step(ev, x, free, lower, upper, lam, scaling,
                                                  lam_max, xtol)
            if stop:
                status = stop
                break
            trial = _checked(evaluate(trial_x.copy()), x.size)
            ratio = (ev.energy - trial.energy) / predicted if _finite(trial) else -np.inf
            accepted = ratio > _ACCEPT
            stop = None
            if accepted and _moved(ev, trial) <= ptol:
                stop = "ptol"
            elif accepted and ratio > 0.25 and ev.energy - trial.energy <= ftol * abs(ev.energy):
                stop = "ftol"
            record = {"iteration": len(history) + 1, "lam": lam,
                      "trial_energy": float(trial.energy),
                      "step_norm": float(np.linalg.norm(trial_x - x)), "accepted": bool(accepted),
                      "ratio": float(ratio), "n_active": int(x.size - free.sum()), "extension": False}
            if accepted:
                # The model underestimated the decrease (residuals that vanish rather
                # than shrink, e.g. pixels becoming covered): try the step once more.
                extend = trial_x - x if ratio > _EXTEND and not stop else None
                streak = 0
                x, ev = trial_x, trial
                lam = max(lam * max(1 / 3, 1 - (2 * ratio - 1) ** 3), _LAM_MIN)
                nu = 2.0
            else:
                lam, nu = lam * nu, nu * 2
        record.update(energy=float(ev.energy), terms=dict(ev.terms))
        history.append(record)
        if callback is not None and callback(x.copy(), record):
            status = "callback"
            break
        if stop:
            status = stop
            break
        if lam > lam_max:
            status = "lam_max"
            break
    return OptimizeResult(x, float(ev.energy), len(history), status in CONVERGED, status,
                          lam, history, ev)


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


def _cholesky_solve(A, b) -> np.ndarray:
    """x with A x = b for a symmetric positive definite A, by LAPACK (potrf, potrs); else LinAlgError."""
    if b.size == 0:
        return np.zeros(0)
    factor, info = lapack.dpotrf(A, lower=True)
    if info != 0:
        raise LinAlgError("the damped system is not positive definite")
    x, info = lapack.dpotrs(factor, b, lower=True)
    if info != 0:
        raise LinAlgError(f"potrs failed (info {info})")
    return x


def _bounded_step(H, G, w, lam, x, free, lower, upper) -> np.ndarray:
    """δ solving ``(H + λW) δ = −g`` on the free parameters, kept in the box.

    Parameters that the step would push through a bound are held at it and the
    others re-solved, ``(H_mm + λW_m) δ_m = −(g_m + H_mb δ_b)``, up to three
    times; what still overshoots is then clipped. Raises ``LinAlgError`` when
    the damped system is not positive definite.
    """
    move = free.copy()
    d = np.zeros_like(x)
    for _ in range(3):
        held = ~move
        rhs = -(G[move] + H[np.ix_(move, held)] @ d[held])
        A = H[np.ix_(move, move)]
        A[np.diag_indices_from(A)] += lam * w[move]
        d[move] = _cholesky_solve(A, rhs)
        target = np.clip(x + d, lower, upper)
        hit = move & (target != x + d)
        d = target - x
        if not hit.any():
            break
        move &= ~hit
    return d


def _step(ev: Evaluation, x, free, lower, upper, lam, scaling, lam_max, xtol):
    """Solve ``(H + λW) δ = −g`` on the free parameters and project ``x + δ`` into the box.

    ``λ`` is raised tenfold while ``H + λW`` is not positive definite or the
    projected step is not predicted to lower the energy (projection can spoil
    a Newton-like step; a larger ``λ`` turns it towards the projected
    gradient, which always descends). Returns ``(trial, predicted, λ, None)``,
    or ``(None, None, λ, stop)`` with ``stop`` ``"xtol"`` or ``"lam_max"``.
    """
    H, G = ev.hessian, ev.gradient
    diag = np.diag(H)
    mean = np.mean(np.abs(diag[free])) if free.any() else 1.0
    mean = mean if mean > 0 else 1.0
    w = np.maximum(diag, _W_FLOOR * mean) if scaling == "diag" else np.full(x.shape, mean)
    xnorm = np.linalg.norm(x)
    while lam <= lam_max:
        try:
            d = _bounded_step(H, G, w, lam, x, free, lower, upper)
        except LinAlgError:
            lam *= 10.0
            continue
        if np.linalg.norm(d) <= xtol * (xtol + xnorm):
            return None, None, lam, "xtol"
        predicted = -(G @ d + 0.5 * d @ H @ d)
        if predicted > 0:
            return np.clip(x + d, lower, upper), predicted, lam, None  # x + d may round past a bound
        lam *= 10.0
    return None, None, lam, "lam_max"
