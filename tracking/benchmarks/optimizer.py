"""Bench ``fit``: our bounded Levenberg–Marquardt against scipy's trust-region reflective.

The task is a generic bounded nonlinear least-squares problem shaped like pose
fitting: a planar arm of ``n`` links with joint limits, whose joint positions
are pulled towards noisy targets made from a pose that partly breaks the
limits (so some bounds are active at the solution). Energy ``½|r|²``; ours
gets the analytic Gauss–Newton Hessian ``JᵀJ``, scipy the same residuals with
a finite-difference Jacobian (as a fit without derivatives would) and, as a
second peer, the analytic Jacobian.
"""

from __future__ import annotations

import numpy as np

from silpose.engine.optimizer import Evaluation, minimize
from silpose.tracking.bench import Skip, compare, suite

LIMIT = 0.6  # joint limit, radians


class PlanarArm:
    """``n`` unit-sum links; residuals are joint positions minus targets ``(2n,)``."""

    def __init__(self, n: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.n = n
        self.lengths = np.full(n, 1.0 / n)
        truth = rng.uniform(-1.3 * LIMIT, 1.3 * LIMIT, n)
        self.targets = self.positions(truth) + rng.normal(0, 0.002, (n, 2))
        self.lower, self.upper = np.full(n, -LIMIT), np.full(n, LIMIT)
        self.x0 = np.zeros(n)

    def positions(self, x):
        phi = np.cumsum(x)
        return np.cumsum(self.lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1), 0)

    def residuals(self, x):
        return (self.positions(x) - self.targets).ravel()

    def jacobian(self, x):
        # d p_k / d x_i = sum_{j=i..k} l_j (-sin phi_j, cos phi_j) for i <= k
        phi = np.cumsum(x)
        v = self.lengths[:, None] * np.stack([-np.sin(phi), np.cos(phi)], 1)
        tail = np.cumsum(v, 0)                                   # sum_{j<=k}
        head = np.vstack([np.zeros((1, 2)), tail[:-1]])          # sum_{j<i}
        jac = tail[:, None, :] - head[None, :, :]                # (k, i, 2)
        jac *= (np.arange(self.n)[:, None] >= np.arange(self.n)[None, :])[..., None]
        return jac.transpose(0, 2, 1).reshape(2 * self.n, self.n)

    def evaluate(self, x) -> Evaluation:
        r, j = self.residuals(x), self.jacobian(x)
        return Evaluation(0.5 * r @ r, j.T @ r, j.T @ j)


def _scipy(arm: PlanarArm, jac):
    try:
        from scipy.optimize import least_squares
    except ImportError as exc:
        raise Skip("scipy is not installed") from exc
    return least_squares(arm.residuals, arm.x0, jac=jac, bounds=(arm.lower, arm.upper),
                         method="trf", ftol=1e-12, xtol=1e-12, gtol=1e-10)


@suite("fit")
def bench_bounded_lm(quick: bool):
    rows = []
    for n in ([8] if quick else [10, 30]):
        arm = PlanarArm(n)
        impls = {
            "silpose minimize": lambda: minimize(arm.evaluate, arm.x0, arm.lower, arm.upper,
                                                 max_iterations=200),
            "scipy trf (2-point jac)": lambda: _scipy(arm, "2-point"),
            "scipy trf (analytic jac)": lambda: _scipy(arm, arm.jacobian),
        }
        accuracy, notes = {}, {}
        for name, fn in impls.items():
            try:
                res = fn()
            except Skip:
                continue
            if name.startswith("silpose"):
                energy, x = res.energy, res.x
                notes[name] = f"{res.iterations + 1} evaluations (r, J), status {res.status}"
            else:
                energy, x = res.cost, res.x
                notes[name] = f"nfev {res.nfev}, njev {res.njev}, status {res.status}"
            near = np.minimum(x - arm.lower, arm.upper - x) <= 1e-6
            accuracy[name] = {"energy": float(energy), "at_bound": int(near.sum())}
        best = min(a["energy"] for a in accuracy.values())
        for a in accuracy.values():
            a["excess"] = a["energy"] - best
        rows += compare("fit", f"bounded LM, {n}-link planar arm", f"{n} params, {2 * n} residuals",
                        impls, repeats=3 if quick else 7, accuracy=accuracy, notes=notes)
    return rows
