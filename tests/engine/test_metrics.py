"""Accuracy metrics against independent references (scipy's Procrustes, explicit similarities)."""

import numpy as np
import pytest
from scipy.spatial import procrustes
from scipy.spatial.transform import Rotation

from silpose.engine import BodyModel
from silpose.engine.metrics import (EVAL_JOINTS, align_similarity, angle_errors, eval_joints, mpjpe, pa_mpjpe,
                                    sequence_summary)


def test_the_15_joints_are_named_rows_of_the_model():
    model = BodyModel.default(rings=4, segments=6)
    rows = eval_joints(model)
    assert len(rows) == 15 == len(set(rows))
    assert [model.joint_names[i] for i in rows] == list(EVAL_JOINTS.values())


def test_pa_mpjpe_undoes_a_random_similarity(rng):
    truth = rng.normal(size=(15, 3))
    R = Rotation.random(random_state=3).as_matrix()
    est = 1.7 * truth @ R.T + [0.3, -2, 5]
    assert mpjpe(est, truth) > 100
    assert pa_mpjpe(est, truth) == pytest.approx(0, abs=1e-9)


def test_alignment_matches_scipy_procrustes(rng):
    truth = rng.normal(size=(15, 3))
    est = truth @ Rotation.random(random_state=5).as_matrix().T * 0.8 + rng.normal(0, 0.1, (15, 3))
    _, _, disparity = procrustes(truth, est)          # residual of standardised sets
    centred = truth - truth.mean(0)
    sse = ((align_similarity(est, truth) - truth) ** 2).sum()
    assert sse == pytest.approx(disparity * (centred ** 2).sum(), rel=1e-9)


def test_mpjpe_is_the_mean_distance_in_mm():
    truth = np.zeros((2, 3, 3))
    est = truth.copy()
    est[0, 0] = [0.03, 0.04, 0]
    np.testing.assert_allclose(mpjpe(est, truth), [50 / 3, 0])


def test_angle_errors_wrap_and_skip_the_root():
    model = BodyModel.default(rings=4, segments=6)
    x = model.rest_pose()
    y = model.pose(x, root_ry=3.0, l_knee=x[model.index["l_knee"]] + 2 * np.pi + 0.28)
    assert angle_errors(model, y, x) == pytest.approx(np.degrees(0.28) / (model.n_joint - 6))


def test_summary_failures_recovery_and_drift():
    truth = np.zeros((9, 15, 3))
    est = truth.copy()
    est[:, :, 1] = np.linspace(0.01, 0.09, 9)[:, None]    # error grows: drift
    est[4, :, 0] = 0.5                                    # one failed frame, recovered at once
    est[8, :, 0] = 0.5                                    # the last frame fails
    s = sequence_summary(est, truth, ious=np.ones(9))
    assert s["failures"] == 2 and s["recover_frames"] == 1.0 and s["unrecovered"] == 1
    err = mpjpe(est, truth)
    assert s["drift"] == pytest.approx(err[-3:].mean() / err[:3].mean())
    assert s["iou"] == 1.0 and s["joint_2d_px"] is None


def test_frames_without_a_pose_are_counted_not_averaged():
    rng = np.random.default_rng(5)
    truth = rng.normal(size=(6, 15, 3))
    est = truth + 0.01 * rng.normal(size=truth.shape)
    whole = sequence_summary(est[[0, 1, 3, 4, 5]], truth[[0, 1, 3, 4, 5]])
    est[2] = np.inf                                             # lost: no pose logged
    s = sequence_summary(est, truth, est_2d=est[..., :2], truth_2d=truth[..., :2], ious=np.ones(6))
    assert s["no_pose"] == 1 and s["failures"] == 1 and s["unrecovered"] == 0
    for key in ("mpjpe_mm", "pa_mpjpe_mm"):
        assert s[key] == pytest.approx(whole[key])              # the other frames' means
    assert np.isfinite(s["joint_2d_px"]) and s["iou"] == 1.0
