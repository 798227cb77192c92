import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, render_silhouette
from silpose.engine import likelihood as lk
from silpose.engine.prior import non_penetration, reference_pull


@pytest.fixture(scope="module")
def scene():
    model = BodyModel.default(rings=10, segments=16)
    cam = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=320, height=240)
    truth = model.pose(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3)
    obs = lk.Observation(cam, render_silhouette(model, truth, cam))
    rng = np.random.default_rng(3)
    x = truth.copy()
    x[6:model.n_joint] += np.radians(6) * rng.standard_normal(model.n_joint - 6)
    x[:3] += (0.03, -0.02, 0.05)
    return model, cam, obs, model.check(x, clip=True)


def _fd_check(model, cam, obs, x, energy, gradient, columns, *, same_state=None, h=1e-6):
    checked = 0
    for k, c in enumerate(columns):
        up, dn = x.copy(), x.copy()
        up[c] += h
        dn[c] -= h
        if same_state is not None and not (same_state(up) and same_state(dn)):
            continue  # the visibility changed inside the difference: not differentiable there
        fd = (energy(up) - energy(dn)) / (2 * h)
        assert gradient[k] == pytest.approx(fd, rel=1e-3, abs=1e-6 * max(1.0, np.abs(gradient).max())), \
            model.param_names[c]
        checked += 1
    return checked


def test_attraction_and_inside_gradients_match_finite_differences(scene):
    model, cam, obs, x = scene
    cols = np.flatnonzero(model.estimated)
    for name in ("attraction", "inside"):
        f = lk.TERMS[name]
        term = f(lk.view_model(model, x, cam, cols), obs, lk.SIGMA[name])
        assert term.energy > 0
        n = _fd_check(model, cam, obs, x, lambda y: f(lk.view_model(model, y, cam, cols), obs, lk.SIGMA[name]).energy,
                      term.gradient, cols)
        assert n == cols.size


def test_paper_attraction_power_one(scene):
    model, cam, obs, x = scene
    cols = np.flatnonzero(model.estimated)
    term = lk.attraction(lk.view_model(model, x, cam, cols), obs, 1.0, power=1)
    n = _fd_check(model, cam, obs, x,
                  lambda y: lk.attraction(lk.view_model(model, y, cam, cols), obs, 1.0, power=1).energy,
                  term.gradient, cols)
    assert n == cols.size
    assert np.all(np.linalg.eigvalsh(term.hessian) > -1e-9)  # clamped ∂²D keeps H PSD


def test_area_gradient_matches_eq2_where_visibility_is_fixed(scene):
    model, cam, obs, x = scene
    cols = np.flatnonzero(model.estimated)
    view = lk.view_model(model, x, cam, cols)
    term = lk.area(view, obs, 0.05, measure="triangles")
    visible = view.visibility.triangles

    def same(y):
        return np.array_equal(lk.view_model(model, y, cam, cols).visibility.triangles, visible)

    n = _fd_check(model, cam, obs, x,
                  lambda y: lk.area(lk.view_model(model, y, cam, cols), obs, 0.05, measure="triangles").energy,
                  term.gradient, cols, same_state=same)
    assert n >= 0.8 * cols.size
    # Gauss–Newton Hessian of eq. 7: rank one, PSD; eq. 8 adds a symmetric part
    assert np.linalg.matrix_rank(term.hessian) == 1
    full = lk.area(view, obs, 0.05, measure="triangles", second_order=True)
    np.testing.assert_allclose(full.hessian, full.hessian.T)
    assert not np.allclose(full.hessian, term.hessian)


def test_area_measures_agree_with_pixel_count_and_shoelace(scene):
    model, cam, obs, x = scene
    view = lk.view_model(model, x, cam)
    pixels = view.raster.mask.sum()
    # eq. 2 counts only fully visible triangles: a little below the pixel-exact area
    assert 0.9 * pixels < lk.model_area(view) < 1.02 * pixels
    assert lk.area(view, obs, 0.05).energy == pytest.approx(
        (pixels - obs.area) ** 2 / (2 * 0.05**2 * obs.area**2))


@pytest.mark.parametrize("huber", [lk.EXPLANATION_HUBER, None])
def test_explanation_gradient_and_zero_at_truth(scene, huber):
    model, cam, obs, x = scene
    cols = np.flatnonzero(model.estimated)
    view = lk.view_model(model, x, cam, cols)
    term = lk.explanation(view, obs, 2.0, huber=huber)
    assert term.energy > 0
    mask = view.raster.mask

    def same(y):
        return np.array_equal(lk.view_model(model, y, cam, cols).raster.mask, mask)

    n = _fd_check(model, cam, obs, x,
                  lambda y: lk.explanation(lk.view_model(model, y, cam, cols), obs, 2.0, huber=huber).energy,
                  term.gradient, cols, same_state=same)
    assert n >= 0.5 * cols.size


def _speck_scene(scene, away: int):
    """The truth's silhouette with a 5 x 5 speck of foreground ``away`` pixels right of the body."""
    model, cam, obs, _ = scene
    truth = model.pose(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3)
    mask = obs.silhouette.copy()
    ys, xs = np.nonzero(mask)
    row, col = int(ys.mean()), xs.max() + away
    mask[row:row + 5, col:col + 5] = True
    return lk.view_model(model, truth, cam), lk.Observation(cam, mask)


def test_explanation_is_huber_of_the_distance_to_the_nearest_node(scene):
    """Against a brute-force nearest node: every missed pixel's Huber loss, summed and weighted."""
    view, obs = _speck_scene(scene, 30)
    front = np.flatnonzero(view.projection.in_front)
    px = obs.pixels
    missed = px[~view.raster.mask[px[:, 1], px[:, 0]]]
    d = np.sqrt(((missed[:, None, :] - view.projection.xy[front][None]) ** 2).sum(-1)).min(1)
    assert (d > 3 * lk.EXPLANATION_HUBER).any()                # the speck is far beyond the threshold
    k = lk.EXPLANATION_HUBER
    rho = np.where(d > k, 2 * k * d - k * k, d * d)
    sigma = 2.0
    expected = rho.sum() / (2 * sigma**2 * obs.area)
    assert lk.explanation(view, obs, sigma, max_pixels=10**6).energy == pytest.approx(expected, rel=1e-9)


def test_a_far_speck_weighs_by_its_distance_not_its_square(scene):
    """Huber: a speck twice as far costs about twice as much; squared, about four times."""
    near, far = _speck_scene(scene, 40), _speck_scene(scene, 80)
    for huber, low, high in ((lk.EXPLANATION_HUBER, 1.8, 2.2), (None, 3.5, 4.5)):
        ratio = (lk.explanation(*far, 2.0, huber=huber).energy / lk.explanation(*near, 2.0, huber=huber).energy)
        assert low < ratio < high, (huber, ratio)


def test_terms_vanish_or_are_small_at_the_truth(scene):
    model, cam, obs, _ = scene
    truth = model.pose(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3)
    view = lk.view_model(model, truth, cam)
    assert lk.area(view, obs, 0.05).energy == 0.0
    assert lk.explanation(view, obs, 2.0).energy == 0.0
    assert lk.attraction(view, obs, 1.0).energy < 0.05  # rim nodes sit up to half a pixel outside


def test_penetration_gradient_and_rest_pose_is_free(scene):
    model, *_ = scene
    cols = np.flatnonzero(model.estimated)
    rest = model.rest_pose()
    assert non_penetration(model, rest, model.kinematics(rest), cols).energy == 0.0
    # forearm pushed through the torso
    x = model.pose(l_shoulder_z=0.0, l_elbow=np.radians(90), l_shoulder_y=np.radians(-90))
    term = non_penetration(model, x, model.kinematics(x), cols)
    assert term.energy > 0
    n = _fd_check(model, None, None, x, lambda y: non_penetration(model, y, model.kinematics(y), cols).energy,
                  term.gradient, cols)
    assert n == cols.size


def test_reference_pull(scene):
    model, *_ = scene
    cols = np.flatnonzero(model.estimated)
    x = model.rest_pose()
    y = x.copy()
    y[cols[5]] += 0.2
    t = reference_pull(y, x, cols, sigma=0.5)
    assert t.energy == pytest.approx(0.2**2 / (2 * 0.25))
    assert t.gradient[5] == pytest.approx(0.2 / 0.25)


def test_unknown_terms_are_named():
    with pytest.raises(ValueError, match="unknown likelihood term"):
        lk.check_terms(("area", "edges"))


def test_terms_evaluated_together_equal_each_alone(scene):
    """lk.evaluate shares one launch for every term's sums through J; each term's result is its own."""
    model, cam, obs, x = scene
    view = lk.view_model(model, x, cam, np.flatnonzero(model.estimated))
    specs = {"area": (0.05, {"second_order": True}), "attraction": (1.0, {}), "inside": (0.3, {}),
             "explanation": (2.0, {})}
    together = lk.evaluate(view, obs, specs)
    assert list(together) == list(specs)
    for name, (sigma, options) in specs.items():
        alone = lk.TERMS[name](view, obs, sigma, **options)
        assert together[name].energy == alone.energy
        np.testing.assert_allclose(together[name].gradient, alone.gradient, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(together[name].hessian, alone.hessian, rtol=1e-12, atol=1e-9)
    assert lk.evaluate(view, obs, {"attraction": (1.0, {"power": 1})})["attraction"].energy > 0


def test_pixel_scale_divides_the_distance_residuals(scene):
    """D/s and |r|/s: the energies fall by s^p (attraction) and s² (explanation), the area is
    unchanged; and a view at twice the resolution with s = 2 weighs about what the first does."""
    model, cam, obs, x = scene
    cols = np.flatnonzero(model.estimated)
    view = lk.view_model(model, x, cam, cols)
    scaled = lk.Observation(cam, obs.silhouette, pixel_scale=2.0)
    for name, power, options in (("attraction", 2, {}), ("explanation", 2, {"huber": None}), ("area", 0, {})):
        one, two = (lk.TERMS[name](view, o, lk.SIGMA[name], **options) for o in (obs, scaled))
        assert two.energy == pytest.approx(one.energy / 2 ** power, rel=1e-12)
        np.testing.assert_allclose(two.gradient, one.gradient / 2 ** power, rtol=1e-12, atol=1e-15)
    paper = [lk.attraction(view, o, 1.0, power=1).energy for o in (obs, scaled)]
    assert paper[1] == pytest.approx(paper[0] / 2, rel=1e-12)
    big = Camera(2 * cam.fx, 2 * cam.fy, 2 * cam.cx + 0.5, 2 * cam.cy + 0.5, 2 * cam.width, 2 * cam.height,
                 cam.R, cam.t, cam.near)
    truth_big = lk.Observation(big, np.kron(obs.silhouette, np.ones((2, 2), bool)), pixel_scale=2.0)
    for name in ("attraction", "explanation"):
        small = lk.TERMS[name](view, obs, lk.SIGMA[name]).energy
        large = lk.TERMS[name](lk.view_model(model, x, big, cols), truth_big, lk.SIGMA[name]).energy
        assert large == pytest.approx(small, rel=0.15), name
    with pytest.raises(ValueError, match="pixel_scale"):
        lk.Observation(cam, obs.silhouette, pixel_scale=0.0)
