"""Bound-constrained Levenberg–Marquardt on small problems with known answers."""

import numpy as np
import pytest
from hypothesis import given, strategies as st

from silpose.engine.optimizer import CONVERGED, STATUS, Evaluation, minimize


def least_squares(residual, jacobian):
    """Evaluation of ``½|r(x)|²`` with the Gauss–Newton Hessian ``JᵀJ``."""

    def evaluate(x):
        r, j = residual(x), jacobian(x)
        return Evaluation(0.5 * r @ r, j.T @ r, j.T @ j, {"data": 0.5 * r @ r})

    return evaluate


def rosenbrock_gn():
    return least_squares(lambda x: np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]]),
                         lambda x: np.array([[-20 * x[0], 10.0], [-1.0, 0.0]]))


def rosenbrock_exact(x):
    a, b = x
    return Evaluation(100 * (b - a * a) ** 2 + (1 - a) ** 2,
                      np.array([-400 * a * (b - a * a) - 2 * (1 - a), 200 * (b - a * a)]),
                      np.array([[1200 * a * a - 400 * b + 2, -400 * a], [-400 * a, 200.0]]))


def projected_gradient(x, g, lower, upper):
    return np.where(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)), 0.0, g)


def test_quadratic_with_interior_minimum(rng):
    m = rng.normal(size=(8, 6))
    c = rng.uniform(-1, 1, 6)
    evaluate = least_squares(lambda x: m @ (x - c), lambda x: m)
    result = minimize(evaluate, np.zeros(6), -2.0, 2.0)
    assert result.converged, result.status
    np.testing.assert_allclose(result.x, c, atol=1e-7)
    assert result.energy < 1e-12
    assert result.iterations <= 10          # a quadratic: Newton-like steps once λ is small


@pytest.mark.parametrize("scaling", ["diag", "identity"])
@pytest.mark.parametrize("evaluate", [rosenbrock_gn(), rosenbrock_exact], ids=["gauss-newton", "exact"])
@pytest.mark.parametrize("x0", [[-1.2, 1.0], [0.0, 1.5]])
def test_rosenbrock_within_bounds(evaluate, scaling, x0):
    # at (0, 1.5) the exact Hessian is indefinite: Cholesky fails and λ is raised
    result = minimize(evaluate, x0, [-2, -2], [2, 2], scaling=scaling, max_iterations=200)
    assert result.converged, result.status
    np.testing.assert_allclose(result.x, [1.0, 1.0], atol=1e-6)


def test_minimum_outside_the_box_lands_on_the_bound(rng):
    from scipy.optimize import lsq_linear

    m = rng.normal(size=(12, 7))
    b = m @ rng.uniform(-3, 3, 7)            # unconstrained minimum well outside [-1, 1]
    lower, upper = -np.ones(7), np.ones(7)
    evaluate = least_squares(lambda x: m @ x - b, lambda x: m)
    result = minimize(evaluate, np.zeros(7), lower, upper, max_iterations=100)
    exact = lsq_linear(m, b, bounds=(lower, upper), tol=1e-14).x
    assert result.converged, result.status
    np.testing.assert_allclose(result.x, exact, atol=1e-6)
    at_bound = (result.x == lower) | (result.x == upper)
    assert at_bound.sum() >= 2
    assert result.history[-1]["n_active"] >= 1
    g = result.evaluation.gradient
    pg = projected_gradient(result.x, g, lower, upper)
    assert np.abs(pg).max() < 1e-6 * np.abs(g).max()     # KKT
    assert np.abs(g[at_bound]).min() > 1e-3               # bounds really are binding


def test_bounded_rosenbrock_kkt():
    lower, upper = np.array([-2.0, -2.0]), np.array([0.5, 2.0])
    result = minimize(rosenbrock_gn(), [-1.2, 1.0], lower, upper, max_iterations=100)
    assert result.converged, result.status
    np.testing.assert_allclose(result.x, [0.5, 0.25], atol=1e-6)
    assert result.x[0] == 0.5
    pg = projected_gradient(result.x, result.evaluation.gradient, lower, upper)
    assert np.abs(pg).max() < 1e-6


def chained_rosenbrock(n):
    """Extended Rosenbrock residuals in ``n`` dimensions (minimum at all ones)."""

    def residual(x):
        return np.concatenate([10 * (x[1:] - x[:-1] ** 2), 1 - x[:-1]])

    def jacobian(x):
        k = n - 1
        j = np.zeros((2 * k, n))
        i = np.arange(k)
        j[i, i], j[i, i + 1] = -20 * x[:-1], 10.0
        j[k + i, i] = -1.0
        return j

    return least_squares(residual, jacobian)


@given(st.integers(2, 6), st.integers(0, 2**32 - 1))
def test_never_leaves_the_bounds(n, seed):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-3, 1, n)
    upper = lower + rng.uniform(0.0, 3, n)               # sometimes a zero-width box
    x0 = rng.uniform(lower, upper)
    inner = chained_rosenbrock(n)
    seen = []

    def evaluate(x):
        assert np.all(x >= lower) and np.all(x <= upper), x
        seen.append(x)
        return inner(x)

    def callback(x, record):
        assert np.all(x >= lower) and np.all(x <= upper), x

    result = minimize(evaluate, x0, lower, upper, max_iterations=40, callback=callback)
    assert len(seen) == result.iterations + 1
    assert np.all(result.x >= lower) and np.all(result.x <= upper)
    energies = [inner(x0).energy] + [h["energy"] for h in result.history]
    assert np.all(np.diff(energies) <= 0)                # only decreasing steps are taken
    assert result.status in STATUS


def test_lambda_shrinks_on_good_steps_and_grows_on_rejected():
    result = minimize(rosenbrock_gn(), [-1.2, 1.0], -2.0, 2.0, lam0=1e-6, max_iterations=200)
    hist = result.history
    assert result.converged
    pairs = list(zip(hist, hist[1:]))
    good = [(a, b) for a, b in pairs if a["accepted"] and a["ratio"] > 0.75]
    rejected = [(a, b) for a, b in pairs if not a["accepted"]]
    assert good and rejected
    assert all(b["lam"] < a["lam"] for a, b in good)
    assert all(b["lam"] > a["lam"] for a, b in rejected)
    assert all(b["energy"] == a["energy"] for a, b in pairs if not b["accepted"])


def test_a_rejection_halves_the_trust_region_without_an_evaluation():
    # the Hessian underestimates the curvature a hundredfold: every undamped step overshoots
    calls = []

    def evaluate(x):
        calls.append(x.copy())
        return Evaluation(50 * (x[0] - 1) ** 2, np.array([100 * (x[0] - 1)]), np.array([[1.0]]))

    result = minimize(evaluate, [0.0], -1e3, 1e3, lam0=1e-6, max_iterations=100)
    hist = result.history
    assert result.converged and result.x[0] == pytest.approx(1.0, abs=1e-6)
    assert len(calls) == len(hist) + 1                  # one evaluation per trial step, no more
    after = [(a, b) for a, b in zip(hist, hist[1:]) if not a["accepted"]]
    assert after
    # (a fixed factor on λ tries nearly the same step again while λ is far below H's scale)
    assert all(b["step_norm"] <= 0.5 * a["step_norm"] * (1 + 1e-12) for a, b in after)


def test_non_finite_trial_energy_is_a_rejected_step():
    # the Hessian underestimates the curvature a hundredfold: the first steps
    # overshoot into the region where the energy is NaN
    def evaluate(x):
        e = np.nan if x[0] > 3 else 50 * (x[0] - 1) ** 2
        return Evaluation(e, np.array([100 * (x[0] - 1)]), np.array([[1.0]]))

    result = minimize(evaluate, [0.0], -1e3, 1e3, lam0=1e-6, max_iterations=100)
    assert result.converged, result.status
    assert not result.history[0]["accepted"]
    assert result.x[0] == pytest.approx(1.0, abs=1e-6)


def test_zero_diagonal_does_not_make_the_system_singular():
    # the second parameter does not influence the energy at all
    evaluate = least_squares(lambda x: np.array([x[0] - 0.3]), lambda x: np.array([[1.0, 0.0]]))
    for scaling in ("diag", "identity"):
        result = minimize(evaluate, [0.0, 0.7], -1, 1, scaling=scaling)
        assert result.converged, result.status
        np.testing.assert_allclose(result.x, [0.3, 0.7], atol=1e-9)


def test_every_parameter_fixed_at_its_bound_is_converged():
    evaluate = least_squares(lambda x: x - 5.0, lambda x: np.eye(3))
    result = minimize(evaluate, [1.0, 1.0, 1.0], -1.0, 1.0)
    assert (result.status, result.iterations) == ("gtol", 0)
    np.testing.assert_array_equal(result.x, [1.0, 1.0, 1.0])


def test_start_outside_the_bounds_is_clipped_with_a_warning():
    seen = []

    def evaluate(x):
        seen.append(x)
        return rosenbrock_gn()(x)

    with pytest.warns(UserWarning, match="knee.*elbow|elbow.*knee"):
        minimize(evaluate, [5.0, -4.0], [-2, -2], [2, 2], names=["knee", "elbow"])
    np.testing.assert_array_equal(seen[0], [2.0, -2.0])


def test_callback_can_stop():
    result = minimize(rosenbrock_gn(), [-1.2, 1.0], -2, 2, callback=lambda x, rec: rec["iteration"] == 3)
    assert (result.status, result.iterations, result.converged) == ("callback", 3, False)


def test_iteration_cap():
    result = minimize(rosenbrock_gn(), [-1.2, 1.0], -2, 2, max_iterations=4)
    assert (result.status, result.iterations, result.converged) == ("max_iterations", 4, False)
    assert "max_iterations" not in CONVERGED


def test_terms_travel_into_the_history():
    result = minimize(rosenbrock_gn(), [-1.2, 1.0], -2, 2)
    assert all(h["terms"]["data"] == pytest.approx(h["energy"]) for h in result.history)


@pytest.mark.parametrize("x0, lower, upper, match", [
    ([np.nan, 0.0], -1, 1, "NaN"),
    ([0.0, 0.0], [0, 1], [1, 0], "lower > upper"),
    ([0.0, 0.0], [np.nan, 0], 1, "NaN"),
    ([[0.0, 0.0]], -1, 1, "vector"),
])
def test_bad_input(x0, lower, upper, match):
    with pytest.raises(ValueError, match=match):
        minimize(rosenbrock_gn(), x0, lower, upper)


def test_bad_scaling_and_bad_shapes():
    with pytest.raises(ValueError, match="scaling"):
        minimize(rosenbrock_gn(), [0.0, 0.0], -1, 1, scaling="moré")
    with pytest.raises(ValueError, match=r"gradient \(2,\)"):
        minimize(lambda x: Evaluation(0.0, np.zeros(3), np.eye(2)), [0.0, 0.0], -1, 1)


def test_non_finite_energy_at_the_start():
    result = minimize(lambda x: Evaluation(np.inf, np.zeros(2), np.eye(2)), [0.0, 0.0], -1, 1)
    assert (result.status, result.converged, result.iterations) == ("nonfinite_start", False, 0)


def test_ptol_stops_when_the_image_points_stop_moving():
    # points = 100 x (a "camera" with 100 px per unit): Rosenbrock's slow valley
    # ends once a step moves them by no more than ptol px, and not before
    base = rosenbrock_gn()

    def evaluate(x):
        ev = base(x)
        return Evaluation(ev.energy, ev.gradient, ev.hessian, ev.terms, 100.0 * x[None, :])

    full = minimize(evaluate, np.array([-1.2, 1.0]), -3.0, 3.0, max_iterations=200)
    stopped = minimize(evaluate, np.array([-1.2, 1.0]), -3.0, 3.0, max_iterations=200, ptol=0.5)
    assert stopped.status == "ptol" and stopped.converged and "ptol" in STATUS
    assert stopped.iterations < full.iterations
    last = np.array([h["step_norm"] for h in stopped.history if h["accepted"]])[-1]
    assert 100.0 * last <= 0.5 + 1e-12                 # the point moves by 100 |dx|
    assert all(100.0 * h["step_norm"] > 0.5 for h in stopped.history[:-1] if h["accepted"])
    # without points the test never fires
    assert minimize(base, np.array([-1.2, 1.0]), -3.0, 3.0, max_iterations=200, ptol=0.5).status != "ptol"
