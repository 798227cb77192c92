"""The starts a search tries: flips, turns, the mirror, limbs drawn anew, covariance-scaled samples."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from silpose.engine import Camera, fit_frame, iou, render_silhouette
from silpose.engine.hypotheses import (chain_parameters, covariance_samples, heading_turns, kinematic_flips,
                                       limb_resets, limbs, mirror_pose)


def test_a_flipped_limb_keeps_its_image_and_length(model, camera):
    x = model.pose(l_shoulder_x=0.9, r_hip_x=0.7, l_hip_x=0.2, lumbar_x=0.3, r_shoulder_z=1.2)
    kin = model.kinematics(x)
    flips = kinematic_flips(model, x, camera.center, pairs=False)
    moved = 0
    for y in flips:
        k = model.kinematics(y)
        changed = [(p, c) for p, c in limbs(model) if not np.allclose(k.origin[c], kin.origin[c], atol=1e-9)]
        assert len(changed) >= 1
        part, child = changed[0]
        # the end stays on its camera ray (the same pixel) and at the limb's length from the joint
        before, after = camera.project(np.stack([kin.origin[child], k.origin[child]])).xy
        if np.linalg.norm(after - before) < 0.5:
            moved += 1
            assert np.linalg.norm(k.origin[child] - k.origin[part]) == pytest.approx(
                np.linalg.norm(kin.origin[child] - kin.origin[part]), abs=1e-6)
            assert np.linalg.norm(k.origin[child] - kin.origin[child]) > 0.02
        lo, hi = model.limits
        assert np.all(y >= lo) and np.all(y <= hi)
    assert moved >= 2          # the raised arm and leg flip within their limits
    assert len(kinematic_flips(model, x, camera.center)) == len(flips) * (len(flips) + 1) // 2


def test_a_turn_rotates_the_untwisted_body_about_the_vertical_through_its_root(model):
    x = model.pose(root_tx=0.4, root_tz=-0.3, root_ry=0.5, root_rx=0.1, l_shoulder_x=0.9, r_knee=0.7,
                   lumbar_x=0.2)
    before = model.joint_positions(x)
    root = model.kinematics(x).origin[0]
    for turn, y in zip((30.0, -90.0, 180.0), heading_turns(model, x, (30.0, -90.0, 180.0))):
        spun = Rotation.from_euler("y", turn, degrees=True).apply(before - root) + root
        np.testing.assert_allclose(model.joint_positions(y), spun, atol=1e-9)
    # the twists about the spine's and the legs' long axes are undone, the other angles kept
    twisted = model.pose(lumbar_y=0.3, neck_y=-0.2, l_hip_y=0.4, r_hip_y=-0.4, l_elbow=0.5)
    (y,) = heading_turns(model, twisted, (60.0,))
    assert y[model.index["root_ry"]] == pytest.approx(np.deg2rad(60.0))
    assert all(y[model.index[n]] == 0.0 for n in ("lumbar_y", "neck_y", "l_hip_y", "r_hip_y"))
    assert y[model.index["l_elbow"]] == 0.5
    (kept,) = heading_turns(model, twisted, (60.0,), untwist=False)
    assert kept[model.index["lumbar_y"]] == 0.3


def test_the_mirror_puts_each_joint_where_its_opposite_was_and_casts_the_same_silhouettes(model):
    """Turned about, left for right: every joint (but the hinged wrists and ankles, 3 cm) within
    1 cm of its opposite's, the heading turned by π, and about the same silhouette in four views
    around the body; the knee bent forward is what tells them apart (its mirror must bend back)."""
    x = model.pose(root_ry=0.4, l_shoulder_z=0.7, r_shoulder_x=0.6, l_hip_x=0.4, r_hip_x=-0.2, lumbar_z=0.1)
    y = mirror_pose(model, x)
    lo, hi = model.limits
    assert np.all(y >= lo) and np.all(y <= hi)
    assert (y[model.index["root_ry"]] - x[model.index["root_ry"]]) % (2 * np.pi) == pytest.approx(np.pi, abs=0.05)
    names = [p.name for p in model.parts]
    opposite = [names.index({"l_": "r_", "r_": "l_"}.get(n[:2], n[:2]) + n[2:]) for n in names]
    gap = np.linalg.norm(model.kinematics(y).origin - model.kinematics(x).origin[opposite], axis=1)
    hinged = [names.index(n) for n in ("l_hand", "r_hand", "l_foot", "r_foot")]
    assert np.delete(gap, hinged).max() < 0.01 and gap.max() < 0.03
    ring = [Camera.look_at((4 * np.sin(a), 1.0, 4 * np.cos(a)), (0, 0.9, 0), width=240, height=180)
            for a in np.linspace(0, 2 * np.pi, 4, endpoint=False)]
    assert min(iou(render_silhouette(model, x, c), render_silhouette(model, y, c)) for c in ring) > 0.85
    bent = model.pose(l_hip_x=0.9, l_knee=1.2)
    worst = min(iou(render_silhouette(model, bent, c), render_silhouette(model, mirror_pose(model, bent), c))
                for c in ring)
    assert worst < 0.85


def test_a_limb_reset_draws_one_limb_anew_within_its_limits(model):
    """Start i draws limb i mod 4 (left arm, left leg, right arm, right leg), every estimated angle of
    it within its limits, and nothing else; angles not estimated stay."""
    x = model.pose(l_elbow=0.5, r_knee=0.4, lumbar_z=0.1)
    lo, hi = model.limits
    arm, leg, other_arm, other_leg = chain_parameters(model)[:4]
    starts = limb_resets(model, x, 8, np.random.default_rng(1))
    for i, y in enumerate(starts):
        moved = np.flatnonzero(y != x)
        assert set(moved) == set((arm, leg, other_arm, other_leg)[i % 4])
        assert np.all(y >= lo) and np.all(y <= hi)
    cols = np.setdiff1d(np.flatnonzero(model.estimated), [model.index["l_elbow"]])
    for y in limb_resets(model, x, 4, np.random.default_rng(2), cols)[::4]:
        assert y[model.index["l_elbow"]] == x[model.index["l_elbow"]] and (y[arm] != x[arm]).sum() == arm.size - 1


def test_covariance_samples_follow_the_inverse_hessian(model, camera):
    truth = model.pose(l_elbow=0.8, r_knee=0.5)
    res = fit_frame(model, camera, render_silhouette(model, truth, camera), truth, max_iterations=2)
    rng = np.random.default_rng(0)
    samples = np.array(covariance_samples(model, res, 400, 1e-3, rng))
    cols = np.flatnonzero(model.estimated)
    d = samples[:, cols] - res.params[cols]
    # at a small scale (a few degrees at most) nothing is capped or clipped: the spread is scale² H⁻¹
    eig, V = np.linalg.eigh(res.hessian)
    stiff = V[:, -1]                               # the best-determined direction moves least
    loose = V[:, np.argmax(eig > 1e-6 * eig.max())]
    assert np.std(d @ stiff) < np.std(d @ loose)
    assert np.std(d @ stiff) == pytest.approx(1e-3 / np.sqrt(eig[-1]), rel=0.2)


def test_chains_split_the_estimated_parameters(model):
    chains = chain_parameters(model)
    flat = np.concatenate(chains)
    assert len(flat) == len(set(flat.tolist()))                     # disjoint
    assert set(flat.tolist()) == set(np.flatnonzero(model.joint_mask).tolist())   # every angle and the root
