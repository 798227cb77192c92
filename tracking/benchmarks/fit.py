"""Bench ``fit`` on the body model: one LM iteration, B hypotheses in one batch, a whole frame
(fit_frame, search_frame), and scipy on the same energy.

The energy is :func:`~silpose.engine.fit.fit_frame`'s default: the paper's
``("area", "attraction")`` in one view plus the non-penetration prior. Targets
are the basin study's (:func:`basin.targets`): rendered from a *different*
body, with the noise of background subtraction, then smoothed; fits start
from the truth plus 3° of joint noise (:func:`basin.perturbed_start`, seeded) and are
scored against the clean target.

For peers the energy is written as residuals, ``f = ½|r|²``: one for the area,
``(S_a − S_g) / (S_g σ_a)``; one per node for the attraction,
``D(r_i) / (σ_s √N)`` (0 behind the camera; the attraction's power is 2); one
per sphere pair for non-penetration, ``max(0, depth) / σ_p``. The one-iteration
row checks ``½|r|²`` against the analytic evaluation's energy. The residuals
use the same rasteriser and field sampler as ours (energy only, no
Jacobians), so the peers differ from us in the derivatives and the solver, not
in the kernels. (The suite's generic bounded-LM row is in :mod:`optimizer`.)
"""

from __future__ import annotations

import numpy as np

from silpose.engine import BodyModel, Camera, fit_frame, iou, project_model, render_silhouette, search_frame
from silpose.engine import likelihood as lk
from silpose.engine.optimizer import Evaluation
from silpose.engine.prior import SIGMA_PENETRATION, non_penetrations, sphere_tree
from silpose.kernels import rasterize
from silpose.tracking.bench import Skip, compare, suite
from silpose.tracking.benchmarks.basin import perturbed_start, targets

START_DEG = 3.0   # joint noise of the start, degrees
FD_STEP = 1e-3    # radians / metres: the area counts pixels, a smaller step sees it flat
LAM = 1e-3        # the relative damping of the one-iteration solve (fit_frame's lam0)


def camera(width: int = 640, height: int = 480) -> Camera:
    """The basin study's camera at any image size.

    The vertical field of view is fixed, so the focal length scales with the
    height and the person covers the same fraction of the image.
    """
    return Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=width, height=height)


def frames(model: BodyModel, cam: Camera, n: int):
    """``n`` targets with their starts: ``(observed, clean, start)`` each."""
    return [(observed, clean, perturbed_start(model, truth, START_DEG, np.random.default_rng([p, 3])))
            for p, (truth, _, clean, observed) in enumerate(targets(n, cam))]


def evaluate(model: BodyModel, cam: Camera, obs: lk.Observation, x, cols) -> Evaluation:
    """One evaluation of fit_frame's default energy: render, area, attraction, penetration."""
    return evaluate_batch(model, cam, obs, [x], cols)[0]


def evaluate_batch(model: BodyModel, cam: Camera, obs: lk.Observation, xs, cols) -> list[Evaluation]:
    """:func:`evaluate` at B parameter vectors in one batch (one launch per stage, as fit_batch evaluates)."""
    kins = [model.kinematics(x) for x in xs]
    views = lk.view_models(model, xs, cam, cols, kins)
    sums = lk.evaluate_batch(views, obs, {"area": (lk.SIGMA["area"], {}), "attraction": (lk.SIGMA["attraction"], {})})
    out = []
    for terms, penetration in zip(sums, non_penetrations(model, xs, kins, cols)):
        terms = (*terms.values(), penetration)
        out.append(Evaluation(sum(t.energy for t in terms), sum(t.gradient for t in terms),
                              sum(t.hessian for t in terms)))
    return out


def solve(ev: Evaluation, lam: float = LAM) -> np.ndarray:
    """The LM step ``(H + λW) δ = −g`` by Cholesky, W = diag H floored as fit_frame's optimizer does (no bounds)."""
    diag = np.diag(ev.hessian)
    w = np.maximum(diag, 1e-6 * np.abs(diag).mean())
    chol = np.linalg.cholesky(ev.hessian + lam * np.diag(w))
    return -np.linalg.solve(chol.T, np.linalg.solve(chol, ev.gradient))


def residuals(model: BodyModel, cam: Camera, obs: lk.Observation, x) -> np.ndarray:
    """``r`` with ``½|r|²`` equal to :func:`evaluate`'s energy (energy only: no Jacobians)."""
    if lk.ATTRACTION_POWER != 2:
        raise ValueError("these residuals assume the squared attraction (ATTRACTION_POWER = 2)")
    proj = project_model(model, x, cam, jacobian=False)
    covered = rasterize(proj.xy, proj.depth, model.triangles, cam.shape, near=cam.near).covered
    d = np.zeros(model.n_nodes)
    d[proj.in_front] = obs.distance.sample(proj.xy[proj.in_front])[0]
    kin = model.kinematics(x)
    local, radii, owner, a, b = sphere_tree(model, x)
    centres = np.einsum("sij,sj->si", kin.rotation[owner], local) + kin.origin[owner]
    depth = radii[a] + radii[b] - np.linalg.norm(centres[a] - centres[b], axis=1)
    return np.concatenate([[(covered - obs.area) / (obs.area * lk.SIGMA["area"])],
                           d / (lk.SIGMA["attraction"] * np.sqrt(model.n_nodes)),
                           np.maximum(depth, 0.0) / SIGMA_PENETRATION])


def fd_evaluation(model: BodyModel, cam: Camera, obs: lk.Observation, x, cols) -> Evaluation:
    """The peer of :func:`evaluate`: Gauss–Newton from central differences of :func:`residuals`.

    ``2 K`` energy-only evaluations (K = 34 joint parameters; one-sided at a
    joint limit), ``g = Jᵀr``, ``H = JᵀJ``.
    """
    r = residuals(model, cam, obs, x)
    lo, hi = model.limits
    J = np.empty((r.size, cols.size))
    for k, c in enumerate(cols):
        up, dn = x.copy(), x.copy()
        up[c] = min(x[c] + FD_STEP, hi[c])
        dn[c] = max(x[c] - FD_STEP, lo[c])
        J[:, k] = (residuals(model, cam, obs, up) - residuals(model, cam, obs, dn)) / (up[c] - dn[c])
    return Evaluation(0.5 * float(r @ r), J.T @ r, J.T @ J)


def least_squares(model: BodyModel, cam: Camera, silhouette, start, max_nfev=None):
    """scipy's trust-region reflective on :func:`residuals`: same start and bounds, fit_frame's tolerances.

    The distance field is built inside, as fit_frame builds its own. Returns
    ``(params, scipy result)``.
    """
    try:
        from scipy.optimize import least_squares as trf
    except ImportError as exc:
        raise Skip("scipy is not installed") from exc
    obs = lk.Observation(cam, silhouette)
    cols = np.flatnonzero(model.estimated)
    lo, hi = model.limits

    def full(xe):
        x = start.copy()
        x[cols] = xe
        return x

    res = trf(lambda xe: residuals(model, cam, obs, full(xe)), start[cols], jac="2-point",
              bounds=(lo[cols], hi[cols]), method="trf", diff_step=FD_STEP, max_nfev=max_nfev,
              ftol=1e-4, xtol=1e-5, gtol=1e-6)
    return full(res.x), res


def _energy_check(model, cam, obs, x, cols) -> float:
    """|½|r|² − E| / E at ``x``: do the peers' residuals define the same energy?"""
    r = residuals(model, cam, obs, x)
    e = evaluate(model, cam, obs, x, cols).energy
    return float(abs(0.5 * r @ r - e) / e)


def one_iteration_rows(model: BodyModel, cam: Camera, observed, start, *, peer: bool, repeats: int,
                       suite_name: str = "fit"):
    """One LM iteration (evaluate + Cholesky) at ``start``; with ``peer``, the FD version beside it."""
    obs = lk.Observation(cam, observed)
    obs.distance  # noqa: B018  (built once per frame, as in fit_frame)
    cols = np.flatnonzero(model.estimated)
    impls = {"silpose (analytic g, H)": lambda: solve(evaluate(model, cam, obs, start, cols))}
    accuracy = {"energy_match_residuals": _energy_check(model, cam, obs, start, cols)}
    notes = {"silpose (analytic g, H)": "view_model + area + attraction + penetration + Cholesky; "
                                        "target <= 5 ms at 640x480"}
    if peer:
        impls["numpy central differences"] = lambda: solve(fd_evaluation(model, cam, obs, start, cols))
        g = evaluate(model, cam, obs, start, cols).gradient
        g_fd = fd_evaluation(model, cam, obs, start, cols).gradient
        accuracy["gradient_cosine_vs_fd"] = float(g @ g_fd / np.linalg.norm(g) / np.linalg.norm(g_fd))
        notes["numpy central differences"] = (f"Gauss-Newton from {2 * cols.size} energy-only evaluations "
                                              f"(step {FD_STEP:g}): what a fit without derivatives does")
    size = f"{model.n_nodes} nodes, {cols.size} params, {cam.width}x{cam.height}"
    return compare(suite_name, "one LM iteration", size, impls, repeats=repeats,
                   accuracy={"silpose (analytic g, H)": accuracy}, notes=notes)


HYPOTHESES = (1, 16, 64, 256)   # batch sizes of the "evaluate B hypotheses" rows
HYPOTHESIS_DEG = 5.0            # joint noise of each hypothesis around the start, degrees


def batch_rows(model: BodyModel, cam: Camera, observed, start, *, sizes=HYPOTHESES, repeats: int = 7):
    """One evaluation of B hypotheses at once (:func:`evaluate_batch`), per B a row: the whole batch's
    time, and per hypothesis beside it (against B = 1, a single evaluation through the same code)."""
    obs = lk.Observation(cam, observed)
    obs.distance  # noqa: B018
    cols = np.flatnonzero(model.estimated)
    rng = np.random.default_rng(14)
    lo, hi = model.limits
    rows, single = [], None
    for b in sizes:
        xs = []
        for _ in range(b):
            x = start.copy()
            x[6:model.n_joint] += np.radians(HYPOTHESIS_DEG) * rng.standard_normal(model.n_joint - 6)
            xs.append(np.clip(x, lo, hi))
        energies = [e.energy for e in evaluate_batch(model, cam, obs, xs, cols)]
        alone = evaluate(model, cam, obs, xs[-1], cols).energy
        row, = compare("fit", "evaluate B hypotheses", f"{b} hypotheses", {"silpose evaluate_batch": lambda:
                       evaluate_batch(model, cam, obs, xs, cols)}, repeats=max(3, repeats if b <= 64 else 3))
        per = row.median_ms / b
        single = per if b == 1 else single
        row.accuracy = {"per_hypothesis_ms": round(per, 3),
                        "last_equals_alone": bool(energies[-1] == alone)}
        if single:
            row.accuracy["per_hypothesis_vs_single"] = round(per / single, 3)
        row.note = (f"{model.n_nodes} nodes, {cam.width}x{cam.height}: render + area + attraction + penetration "
                    f"for each hypothesis (start + N(0, {HYPOTHESIS_DEG:g} deg) per joint); target at 64: "
                    "per hypothesis <= half of B = 1")
        rows.append(row)
    return rows


class _Cycle:
    """Each call runs ``fn(frame)`` on the next frame (round robin), keeping the last result per frame.

    :func:`compare` calls ours and the peer alternately the same number of
    times, so both see the frames in the same order: the median is over frames.
    """

    def __init__(self, fn, n: int):
        self.fn, self.n, self.calls, self.results = fn, n, 0, {}

    def __call__(self):
        i = self.calls % self.n
        self.calls += 1
        self.results[i] = self.fn(i)


def whole_frame_rows(model: BodyModel, cam: Camera, quick: bool):
    """fit_frame beside scipy's least_squares on the same energy, from the same starts."""
    cases = frames(model, cam, 2 if quick else 3)
    cols = np.flatnonzero(model.estimated)
    max_nfev = 2 if quick else None

    def ours(i):
        res = fit_frame(model, cam, cases[i][0], cases[i][2])
        return res.params, res.timings["evaluations"]

    def peer(i):
        x, res = least_squares(model, cam, cases[i][0], cases[i][2], max_nfev)
        return x, res.nfev + res.njev * cols.size

    runs = {"silpose fit_frame": _Cycle(ours, len(cases)),
            "scipy least_squares trf (2-point)": _Cycle(peer, len(cases))}
    rows = compare("fit", "fit_frame, one frame", f"{model.n_nodes} nodes, {cols.size} params, "
                   f"{cam.width}x{cam.height}, {len(cases)} frames", runs,
                   repeats=len(cases) * (1 if quick else 2))
    observations = [lk.Observation(cam, t[0]) for t in cases]
    energies = {}
    for row in rows:
        results = [r for _, r in sorted(runs[row.impl].results.items())]
        if not results:
            continue
        energies[row.impl] = [evaluate(model, cam, o, x, cols).energy
                              for o, (x, _) in zip(observations, results)]
        row.accuracy = {"energy": round(float(np.mean(energies[row.impl])), 5),
                        "iou": round(float(np.mean([iou(render_silhouette(model, x, cam), t[1])
                                                    for (x, _), t in zip(results, cases)])), 4)}
        row.note = f"evaluations per frame {[n for _, n in results]}"
    start = np.mean([evaluate(model, cam, o, t[2], cols).energy for o, t in zip(observations, cases)])
    ours_row, peer_row = rows
    ours_row.accuracy["start_energy"] = round(float(start), 5)
    if len(energies) == 2:
        lower = sum(a <= b for a, b in zip(*energies.values()))
        ours_row.accuracy["frames_energy_le_peer"] = f"{lower}/{len(cases)}"
    ours_row.note += " (with g, H); distance field + LM + final IoU; target <= 50 ms at 640x480, >= 10x scipy"
    if peer_row.median_ms:
        peer_row.note += (f" (energy only, Jacobian by 2-point, diff_step {FD_STEP:g}); same residual energy, "
                          "start, bounds, ftol/xtol/gtol" + (f"; capped at max_nfev={max_nfev}" if max_nfev else ""))
    return rows + search_rows(model, cam, cases, observations, quick)


def search_rows(model: BodyModel, cam: Camera, cases, observations, quick: bool):
    """search_frame on fit_frame's frames and starts (the same energy): its time, energy and IoU."""
    cols = np.flatnonzero(model.estimated)
    kw = dict(hypotheses=16, rounds=1) if quick else dict(hypotheses=64)

    def ours(i):
        res = search_frame(model, cam, cases[i][0], cases[i][2], **kw)
        return res.params, res.hypotheses

    run = _Cycle(ours, len(cases))
    row, = compare("fit", "search_frame, one frame", f"{model.n_nodes} nodes, {cols.size} params, "
                   f"{cam.width}x{cam.height}, {len(cases)} frames", {f"silpose search_frame ({kw['hypotheses']} "
                   "hypotheses)": run}, repeats=len(cases))
    results = [r for _, r in sorted(run.results.items())]
    row.accuracy = {"energy": round(float(np.mean([evaluate(model, cam, o, x, cols).energy
                                                   for o, (x, _) in zip(observations, results)])), 5),
                    "iou": round(float(np.mean([iou(render_silhouette(model, x, cam), t[1])
                                                for (x, _), t in zip(results, cases)])), 4)}
    row.note = (f"hypotheses tried per frame {[n for _, n in results]}; the fits from the start and from its "
                "held fits (trust regions 10, 20, 40°), then rounds of covariance-scaled samples + kinematic "
                "flips refined by fit_batch (the paper's pair)")
    return [row]


def views_rows(model: BodyModel, cam: Camera, quick: bool):
    """fit_frame in four views around the body: the views in one batch (one launch per stage for
    all of them) beside one view per batch (``fit.BATCH_MEMBERS = 1``, how every view was evaluated
    before), from the same starts; the fits must be the same to the last bit."""
    from silpose.engine import fit as fit_module

    poses = [truth for truth, *_ in targets(2 if quick else 3, cam)]
    starts = [perturbed_start(model, truth, START_DEG, np.random.default_rng([p, 3])) for p, truth in enumerate(poses)]
    centre = model.mesh(poses[0]).vertices.mean(axis=0)
    cams = [Camera.look_at(centre + 4.0 * np.array([np.sin(a), 0.1, np.cos(a)]), centre, width=cam.width,
                           height=cam.height) for a in np.radians([0.0, 90.0, 180.0, 270.0])]
    views = [[lk.Observation(c, render_silhouette(model, truth, c)) for c in cams] for truth in poses]

    def fit(i, members):
        default, fit_module.BATCH_MEMBERS = fit_module.BATCH_MEMBERS, members
        try:
            res = fit_frame(model, cams, views[i], starts[i], max_iterations=8)
        finally:
            fit_module.BATCH_MEMBERS = default
        return res.params, res.energy

    runs = {"silpose fit_frame, views batched": _Cycle(lambda i: fit(i, fit_module.BATCH_MEMBERS), len(poses)),
            "silpose fit_frame, one view per batch": _Cycle(lambda i: fit(i, 1), len(poses))}
    rows = compare("fit", "fit_frame, 4 views", f"{model.n_nodes} nodes, 4 x {cam.width}x{cam.height}, "
                   f"{len(poses)} frames, 8 iterations", runs, repeats=len(poses) * (1 if quick else 3))
    ours, peer = ([r for _, r in sorted(runs[row.impl].results.items())] for row in rows)
    rows[0].accuracy = {"same_fits": all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(ours, peer))}
    return rows


@suite("fit")
def bench_fit(quick: bool):
    model = BodyModel.default(*((8, 12) if quick else (15, 24)))
    cam = camera(*((320, 240) if quick else (640, 480)))
    observed, _, start = frames(model, cam, 1)[0]
    return (one_iteration_rows(model, cam, observed, start, peer=True, repeats=2 if quick else 15)
            + batch_rows(model, cam, observed, start, sizes=(1, 16) if quick else HYPOTHESES,
                         repeats=2 if quick else 7)
            + whole_frame_rows(model, cam, quick) + views_rows(model, cam, quick))
