"""fit_batch: B fits stepped together give what fit_frame gives from each start alone."""

import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, fit_batch, fit_frame, render_silhouette
from silpose.engine import likelihood as lk


@pytest.fixture(scope="module")
def scene(model, camera):
    truth = model.pose(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3)
    return truth, render_silhouette(model, truth, camera)


def start(model, truth, deg, seed):
    rng = np.random.default_rng(seed)
    x = truth.copy()
    x[6:model.n_joint] += np.radians(deg) * rng.standard_normal(model.n_joint - 6)
    x[:3] += rng.normal(0, 0.002 * deg, 3)
    return model.check(x, clip=True)


def same(batched, alone):
    assert batched.energy == pytest.approx(alone.energy, rel=1e-9)
    assert batched.iterations == alone.iterations and batched.status == alone.status
    np.testing.assert_allclose(batched.params, alone.params, rtol=0, atol=1e-9)


def test_identical_starts_give_fit_frames_result(model, camera, scene):
    truth, sil = scene
    x0 = start(model, truth, 5.0, seed=1)
    alone = fit_frame(model, camera, sil, x0, max_iterations=12)
    for res in fit_batch(model, camera, sil, [x0] * 4, max_iterations=12):
        same(res, alone)


def test_mixed_starts_stop_each_on_their_own(model, camera, scene):
    truth, sil = scene
    near = start(model, truth, 1.0, seed=2)
    far = start(model, truth, 25.0, seed=3)
    bad = truth.copy()
    bad[:3] += (1.5, 0.0, 0.0)                       # beside the silhouette: a fit that gets nowhere fast
    inits = [near, far, bad, near]
    results = fit_batch(model, camera, sil, inits, max_iterations=10)
    for res, x0 in zip(results, inits):
        same(res, fit_frame(model, camera, sil, x0, max_iterations=10))
    assert len({r.iterations for r in results}) > 1       # they did not run in lockstep
    assert results[0].iou > results[2].iou


def test_bounds_hold_for_every_member(model, camera, scene):
    truth, sil = scene
    lo, hi = model.limits
    inits = []
    for seed in range(4):
        x = start(model, truth, 40.0, seed=10 + seed)
        joints = np.arange(6, model.n_joint)
        x[joints[seed::4]] = (lo if seed % 2 else hi)[joints[seed::4]]   # some joints at a limit
        inits.append(x)
    seen = {m: [] for m in range(len(inits))}
    results = fit_batch(model, camera, sil, inits, max_iterations=8,
                        callback=lambda m, x, rec: seen[m].append(x) and False)
    cols = np.flatnonzero(model.estimated)
    for m, res in enumerate(results):
        assert np.all(res.params >= lo) and np.all(res.params <= hi)
        assert seen[m] and all(np.all(x >= lo[cols]) and np.all(x <= hi[cols]) for x in seen[m])


def test_batched_terms_equal_each_view_alone(model, camera, scene):
    truth, sil = scene
    obs = lk.Observation(camera, sil)
    cols = np.flatnonzero(model.estimated)
    xs = [start(model, truth, 10.0, seed=s) for s in range(3)]
    options = {name: (lk.SIGMA[name], {}) for name in ("area", "attraction", "explanation", "inside")}
    together = lk.evaluate_batch(lk.view_models(model, xs, camera, cols), obs, options)
    for x, terms in zip(xs, together):
        alone = lk.evaluate(lk.view_model(model, x, camera, cols), obs, options)
        for name in options:
            assert terms[name].energy == alone[name].energy
            np.testing.assert_array_equal(terms[name].gradient, alone[name].gradient)
            np.testing.assert_array_equal(terms[name].hessian, alone[name].hessian)


def test_init_is_clipped_into_the_limits(model, camera, scene):
    truth, sil = scene
    x = truth.copy()
    x[model.index["l_knee"]] = -0.5
    with pytest.warns(UserWarning, match="l_knee"):
        res = fit_batch(model, camera, sil, [x, truth], max_iterations=1)
    assert res[0].params[model.index["l_knee"]] >= model.limits[0][model.index["l_knee"]]


def test_a_reference_per_start(model, camera, scene):
    truth, sil = scene
    inits = [start(model, truth, 8.0, seed=s) for s in (20, 21)]
    together = fit_batch(model, camera, sil, inits, reference=np.stack(inits), max_iterations=4)
    for res, x0 in zip(together, inits):
        same(res, fit_frame(model, camera, sil, x0, reference=x0, max_iterations=4))
    with pytest.raises(ValueError, match="reference"):
        fit_batch(model, camera, sil, inits, reference=np.zeros((3, len(truth))))


def test_the_views_of_a_scene_in_one_batch_equal_each_camera_alone(model, camera, scene):
    """Poses × cameras as one batch (one launch per stage): each member's terms are those of its
    pose seen by its camera alone, bit for bit; cameras of different sizes cannot share a batch."""
    truth, _ = scene
    cams = [camera, Camera.look_at((3.0, 1.4, 2.0), (0, 0.9, 0), width=camera.width, height=camera.height)]
    obs = [lk.Observation(c, render_silhouette(model, truth, c)) for c in cams]
    cols = np.flatnonzero(model.estimated)
    xs = [start(model, truth, 10.0, seed=s) for s in range(2)]
    options = {name: (lk.SIGMA[name], {}) for name in ("area", "attraction", "explanation")}
    members = [(x, c, o) for c, o in zip(cams, obs) for x in xs]
    views = lk.view_models(model, [x for x, _, _ in members], [c for _, c, _ in members], cols)
    together = lk.evaluate_batch(views, [o for _, _, o in members], options)
    for (x, c, o), terms in zip(members, together):
        alone = lk.evaluate(lk.view_model(model, x, c, cols), o, options)
        for name in options:
            assert terms[name].energy == alone[name].energy
            np.testing.assert_array_equal(terms[name].gradient, alone[name].gradient)
            np.testing.assert_array_equal(terms[name].hessian, alone[name].hessian)
    small = Camera.look_at((3.0, 1.4, 2.0), (0, 0.9, 0), width=camera.width // 2, height=camera.height // 2)
    with pytest.raises(ValueError, match="image size"):
        lk.view_models(model, xs, [camera, small], cols)


def test_a_fit_over_cameras_of_two_sizes_sums_every_view(model, camera, scene):
    """fit_frame batches the views of one size together and the others apart; its energy is still
    the sum over the views, each evaluated alone."""
    truth, _ = scene
    cams = [camera, Camera.look_at((3.0, 1.4, 2.0), (0, 0.9, 0), width=camera.width // 2, height=camera.height // 2),
            Camera.look_at((-3.0, 1.4, 2.0), (0, 0.9, 0), width=camera.width, height=camera.height)]
    obs = [lk.Observation(c, render_silhouette(model, truth, c)) for c in cams]
    res = fit_frame(model, cams, obs, start(model, truth, 6.0, seed=5), max_iterations=3, penetration=False)
    cols = np.flatnonzero(model.estimated)
    options = {name: (lk.SIGMA[name], {}) for name in ("area", "attraction")}
    alone = [lk.evaluate(lk.view_model(model, res.params, c, cols), o, options) for c, o in zip(cams, obs)]
    assert res.energy == pytest.approx(sum(t.energy for terms in alone for t in terms.values()), rel=1e-12)
    assert res.terms["area"] == pytest.approx(sum(terms["area"].energy for terms in alone), rel=1e-12)


def test_views_split_into_batches_of_a_few_members_give_the_same_fits(model, camera, scene, monkeypatch):
    """``BATCH_MEMBERS`` only says how many (pose, view) pairs share a launch: a fit of two starts
    in three views, batched whole or one view at a time, is the same to the last bit."""
    from silpose.engine import fit as fit_module

    truth, _ = scene
    cams = [camera] + [Camera.look_at((3.0 * s, 1.4, 2.0), (0, 0.9, 0), width=camera.width, height=camera.height)
                       for s in (1, -1)]
    obs = [lk.Observation(c, render_silhouette(model, truth, c)) for c in cams]
    inits = [start(model, truth, 8.0, seed=s) for s in (30, 31)]
    whole = fit_batch(model, cams, obs, inits, max_iterations=3)
    monkeypatch.setattr(fit_module, "BATCH_MEMBERS", 2)
    split = fit_batch(model, cams, obs, inits, max_iterations=3)
    for a, b in zip(whole, split):
        assert a.energy == b.energy and a.iterations == b.iterations
        np.testing.assert_array_equal(a.params, b.params)


def test_silhouettes_rendered_together_equal_each_camera_alone(model, camera, scene):
    from silpose.engine import render_silhouettes
    from silpose.kernels import rasterize

    truth, _ = scene
    cams = [camera, Camera.look_at((3.5, 1.4, 2.0), (0, 0.9, 0), width=camera.width, height=camera.height),
            Camera.look_at((-3.0, 1.0, -2.5), (0, 0.9, 0), width=48, height=40)]   # two sizes
    masks = render_silhouettes(model, truth, cams)
    vertices = model.mesh(truth).vertices
    for mask, cam in zip(masks, cams):
        proj = cam.project(vertices)        # one placement alone, every triangle drawn
        alone = rasterize(proj.xy, proj.depth, model.triangles, cam.shape, near=cam.near).mask
        assert mask.shape == cam.shape and mask.any()
        np.testing.assert_array_equal(mask, alone)
