import warnings

import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, Evaluation, fit_frame, iou, minimize, render_silhouette
from silpose.engine.prior import non_penetration


@pytest.fixture(scope="module")
def model():
    return BodyModel.default()


@pytest.fixture(scope="module")
def camera():
    return Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=640, height=480)


POSES = [dict(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3, lumbar_x=0.1),
         dict(l_shoulder_z=0.6, r_shoulder_z=0.5, r_elbow=1.2, l_hip_z=0.3, r_knee=0.4, root_ry=-0.4)]


def perturbed(model, truth, deg, seed):
    rng = np.random.default_rng(seed)
    x = truth.copy()
    x[6:model.n_joint] += np.radians(deg) * rng.standard_normal(model.n_joint - 6)
    x[:3] += rng.normal(0, 0.02, 3)
    return model.check(x, clip=True)


@pytest.mark.parametrize("pose", POSES)
def test_fit_returns_to_the_true_pose(model, camera, pose):
    truth = model.pose(**pose)
    sil = render_silhouette(model, truth, camera)
    init = perturbed(model, truth, 3.0, seed=0)
    before = iou(render_silhouette(model, init, camera), sil)
    seen = []
    res = fit_frame(model, camera, sil, init, max_iterations=20, callback=lambda x, rec: seen.append(x))
    assert res.iou >= 0.97 > before
    # the silhouette handed back is the model's at the result, and the IoU is taken on it
    assert np.array_equal(res.masks[0], render_silhouette(model, res.params, camera))
    assert res.iou == pytest.approx(iou(res.masks[0], sil), abs=1e-12)
    assert res.energy < res.history[0]["trial_energy"] or res.energy < res.history[0]["energy"] * 1.0 + 1e-12
    # every iterate inside the joint limits
    lo, hi = model.limits
    cols = np.flatnonzero(model.estimated)
    for x in seen:
        assert np.all(x >= lo[cols] - 1e-12) and np.all(x <= hi[cols] + 1e-12)
    err = np.linalg.norm(camera.project(model.joint_positions(truth)).xy
                         - camera.project(model.joint_positions(res.params)).xy, axis=1).mean()
    assert err < 2.0
    assert set(res.terms) >= {"area", "attraction", "penetration"}
    assert res.iterations == len(res.history)


def test_two_views_resolve_what_one_cannot(model, camera):
    side = Camera.look_at((4.0, 1.0, 0.5), (0, 0.9, 0), width=640, height=480)
    truth = model.pose(**POSES[0])
    cams = [camera, side]
    sils = [render_silhouette(model, truth, c) for c in cams]
    init = perturbed(model, truth, 3.0, seed=1)
    terms = ("area", "attraction", "explanation")
    both = fit_frame(model, cams, sils, init, terms=terms, max_iterations=30)
    scores = [iou(render_silhouette(model, both.params, c), s) for c, s in zip(cams, sils)]
    assert min(scores) >= 0.97
    front = fit_frame(model, camera, sils[0], init, terms=terms, max_iterations=30)
    assert iou(render_silhouette(model, front.params, side), sils[1]) < min(scores)  # depth ambiguity
    one = fit_frame(model, camera, sils[0], init, max_iterations=0)
    two = fit_frame(model, cams, sils, init, max_iterations=0)
    assert two.terms["area"] > one.terms["area"]  # the terms sum over the views


def test_penetration_descent_separates_the_parts(model):
    cols = np.flatnonzero(model.estimated)
    x0 = model.pose(l_shoulder_z=0.0, l_elbow=np.radians(90), l_shoulder_y=np.radians(-90))
    start = non_penetration(model, x0, model.kinematics(x0), cols).energy
    assert start > 0

    def evaluate(xe):
        x = x0.copy()
        x[cols] = xe
        t = non_penetration(model, x, model.kinematics(x), cols)
        return Evaluation(t.energy, t.gradient, t.hessian)

    lo, hi = model.limits
    res = minimize(evaluate, x0[cols], lo[cols], hi[cols], max_iterations=50)
    assert res.energy < 1e-3 * start


def test_bad_input(model, camera):
    x = model.rest_pose()
    sil = render_silhouette(model, x, camera)
    with pytest.raises(ValueError, match="camera is 640x480"):
        fit_frame(model, camera, sil[:100], x)
    with pytest.raises(ValueError, match="bool"):
        fit_frame(model, camera, sil.astype(np.uint8), x)
    with pytest.raises(ValueError, match="NaN"):
        fit_frame(model, camera, sil, np.full_like(x, np.nan))
    with pytest.raises(ValueError, match="2 silhouettes"):
        fit_frame(model, [camera], [sil, sil], x)
    with pytest.raises(ValueError, match="unknown likelihood term"):
        fit_frame(model, camera, sil, x, terms=("edges",))
    empty = fit_frame(model, camera, np.zeros_like(sil), x)
    assert not empty.converged and "empty silhouette" in empty.status
    y = x.copy()
    y[model.index["l_knee"]] = -0.5
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fit_frame(model, camera, sil, y, max_iterations=2)
    assert any("l_knee" in str(w.message) for w in caught)
    assert res.params[model.index["l_knee"]] >= 0.0
