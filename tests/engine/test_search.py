"""search_frame: covariance-scaled samples and kinematic flips around a fit, refined in batches."""

import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, fit_frame, iou, render_silhouette, search_frame
from silpose.engine import search
from silpose.engine.observation import Observation
from scipy.spatial.transform import Rotation

from silpose.engine.search import (chain_parameters, covariance_samples, half_resolution, heading_turns, held_fit,
                                   kinematic_flips, limb_resets, limbs, mirror_pose)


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


def test_in_four_views_a_search_draws_limbs_anew_and_finds_an_arm_that_no_local_step_reaches(model):
    """An arm fitted raised forward and twisted, the person's raised sideways and bent (as the four-view
    mocap's kick began): around the fit no sample leaves its basin; a limb drawn anew does."""
    ring = [Camera.look_at((4 * np.sin(a), 1.2, 4 * np.cos(a)), (0, 0.9, 0), width=240, height=180)
            for a in np.linspace(0, 2 * np.pi, 4, endpoint=False) + 0.3]
    truth = model.pose(root_ry=0.3, l_shoulder_z=0.98, l_shoulder_x=0.24, l_shoulder_y=0.45, l_elbow=2.2, r_knee=0.3)
    wrong = model.pose(truth, l_shoulder_z=2.23, l_shoulder_x=1.03, l_shoulder_y=-1.57, l_elbow=2.4)
    views = [Observation(c, render_silhouette(model, truth, c)) for c in ring]
    opts = dict(terms=("attraction", "explanation"), max_iterations=10, rest=True)
    fit = fit_frame(model, ring, views, wrong, **opts)
    elbow = model.joint_names.index("l_elbow")

    def searched(resets):
        return min((search_frame(model, ring, views, fit, hypotheses=16, rounds=1, continuation=(), flips=False,
                                 mirror=False, resets=resets, seed=seed, **opts) for seed in range(4)),
                   key=lambda r: r.energy)

    without, drawn = searched(0), searched(None)        # by default half the starts in several views
    assert without.energy > 0.9 * fit.energy
    assert drawn.energy < 0.6 * without.energy
    off = np.linalg.norm(model.joint_positions(drawn.params)[elbow] - model.joint_positions(truth)[elbow])
    assert off < 0.1 < np.linalg.norm(model.joint_positions(without.params)[elbow]
                                      - model.joint_positions(truth)[elbow])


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


def test_search_finds_no_worse_than_the_fit_and_counts_its_hypotheses(model, camera):
    truth = model.pose(l_shoulder_x=0.8, l_elbow=0.6, r_hip_x=0.4, root_ry=0.2)
    sil = render_silhouette(model, truth, camera)
    init = model.pose(root_ry=0.2)
    opts = dict(terms=("area", "attraction", "explanation"), max_iterations=10)
    alone = fit_frame(model, camera, sil, init, **opts)
    res = search_frame(model, camera, sil, init, hypotheses=8, rounds=2, refine_iterations=6, **opts)
    assert res.energy <= alone.energy
    assert res.hypotheses in (2 + 8, 2 + 16)      # the fits from the start and from its held fit
    assert res.runner_up == sorted(res.runner_up) and all(e > res.energy for e in res.runner_up)
    with pytest.raises(ValueError, match="hypotheses"):
        search_frame(model, camera, sil, init, hypotheses=0)


def test_a_search_seeded_by_a_fit_samples_around_it_and_refits_it_in_its_batch(model, camera):
    """From a FitResult (a fit held to another objective, here a strong pull to its start): no fit
    from it first, the same samples as a search from its optimum would draw with its H, its free
    refit among the first round's results, and every result of the search's own objective."""
    truth = model.pose(l_shoulder_x=0.8, l_elbow=0.6, r_hip_x=0.4, root_ry=0.2)
    sil = render_silhouette(model, truth, camera)
    opts = dict(terms=("area", "attraction", "explanation"), max_iterations=10)
    held = fit_frame(model, camera, sil, model.pose(root_ry=0.2), reference=model.pose(root_ry=0.2),
                     reference_sigma=0.05, **opts)
    kw = dict(hypotheses=8, rounds=1, refine_iterations=6, seed=3, **opts)
    res = search_frame(model, camera, sil, held, **kw)
    assert res.hypotheses == 8 + 1                 # the samples and the seed's refit, no fit before them
    refit = fit_frame(model, camera, sil, held.params, **{**opts, "max_iterations": 6})
    assert res.energy <= refit.energy * (1 + 1e-9)   # the seed refitted free is among what it chose from
    assert "reference" not in res.terms            # the search's objective, not the seed's
    from_params = search_frame(model, camera, sil, held.params, **kw, continuation=())
    assert from_params.hypotheses == 1 + 8         # its own fit from there first, then the samples


def test_the_screening_ranks_in_the_first_view_and_the_one_most_at_right_angles(model, monkeypatch):
    ring = [Camera.look_at((4 * np.sin(a), 1.2, 4 * np.cos(a)), (0, 0.9, 0), width=64, height=48)
            for a in np.radians([0, 170, 95, 260])]
    truth = model.pose(l_shoulder_x=0.6, r_knee=0.4)
    sils = [render_silhouette(model, truth, c) for c in ring]
    batches = []
    real = search.fit_batch

    def recording(mdl, cams, *args, **kw):
        batches.append([(c.width, float(c.R[2] @ ring[0].R[2])) for c in cams])
        return real(mdl, cams, *args, **kw)

    monkeypatch.setattr(search, "fit_batch", recording)
    kw = dict(hypotheses=4, rounds=1, screen_iterations=1, refine_iterations=1, max_iterations=2, continuation=())
    for count, expected in ((2, [0, 2]), (None, [0, 1, 2, 3])):
        batches.clear()
        search_frame(model, ring, sils, model.pose(), screen_views=count, **kw)
        screened = [b for b in batches if b[0][0] == 32]      # the half-resolution batch
        assert len(screened) == 1
        assert screened[0] == [(32, pytest.approx(float(ring[v].R[2] @ ring[0].R[2]))) for v in expected]
        assert all(len(b) == 4 for b in batches if b[0][0] == 64)   # the fits in every view
    with pytest.raises(ValueError, match="screen_views"):
        search_frame(model, ring, sils, model.pose(), screen_views=0, **kw)


def test_half_resolution_view_sees_the_same_body(model, camera):
    x = model.pose(l_shoulder_x=0.9, r_knee=0.6)
    half = half_resolution(Observation(camera, render_silhouette(model, x, camera), pixel_scale=1.5))
    assert half.silhouette.shape == (camera.height // 2, camera.width // 2)
    assert half.pixel_scale == 0.75                      # the distance terms weigh as at full size
    assert iou(half.silhouette, render_silhouette(model, x, half.camera)) > 0.9   # the camera scaled alike


def test_chains_split_the_estimated_parameters(model):
    chains = chain_parameters(model)
    flat = np.concatenate(chains)
    assert len(flat) == len(set(flat.tolist()))                     # disjoint
    assert set(flat.tolist()) == set(np.flatnonzero(model.joint_mask).tolist())   # every angle and the root


def test_patience_is_the_rounds_in_a_row_that_find_nothing_better():
    model = BodyModel.default(rings=6, segments=8)
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    sil = render_silhouette(model, model.pose(l_elbow=0.6), camera)
    kw = dict(hypotheses=4, rounds=8, turns=(), screen_iterations=1, refine_iterations=2, max_iterations=3, gain=0.0,
              continuation=())
    runs = [search_frame(model, camera, sil, model.pose(), patience=p, **kw) for p in (1, 2, 3)]
    # here the first round improves on the fit and no later one does: each unit of patience is one
    # more round of 4 starts that ends with the same best
    assert [r.hypotheses for r in runs] == [1 + 4 + 4 * p for p in (1, 2, 3)]
    assert len({r.energy for r in runs}) == 1
    with pytest.raises(ValueError, match="patience"):
        search_frame(model, camera, sil, model.pose(), patience=0, **kw)


def test_a_held_fit_moves_no_farther_than_its_trust_region_lets_it():
    model = BodyModel.default(rings=6, segments=8)
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=128, height=96)
    truth = model.pose(l_shoulder_z=1.2, r_hip_x=0.6, l_knee=0.8)
    sil = render_silhouette(model, truth, camera)
    init = model.pose()
    opts = dict(terms=("area", "attraction", "explanation"), max_iterations=15)
    free = fit_frame(model, camera, sil, init, **opts).params
    angles = slice(6, model.n_joint)
    moved = lambda x: float(np.degrees(np.abs(x[angles] - init[angles])).max())
    assert moved(held_fit(model, camera, sil, init, (1.0,), **opts)) < 0.5 * moved(free)
    wide = held_fit(model, camera, sil, init, (10.0, 40.0), **opts)
    energy = lambda x: fit_frame(model, camera, sil, x, **{**opts, "max_iterations": 0}).energy
    assert energy(wide) < energy(init)     # each fit lowers its energy, of which the pull is a part
    assert np.array_equal(held_fit(model, camera, sil, init, (), **opts), init)
    with pytest.raises(ValueError, match="trust regions"):
        held_fit(model, camera, sil, init, (10.0, 0.0))


def test_a_round_that_gains_less_than_its_share_ends_the_search():
    model = BodyModel.default(rings=6, segments=8)
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    sil = render_silhouette(model, model.pose(l_elbow=0.6, r_knee=0.5), camera)
    kw = dict(hypotheses=4, rounds=6, turns=(), screen_iterations=1, refine_iterations=2, max_iterations=3,
              continuation=())
    runs = {g: search_frame(model, camera, sil, model.pose(), gain=g, **kw) for g in (0.0, 0.5, 0.99)}
    # no round lowers the energy by 99 %: gain 0.99 stops after the first round, and a round's
    # best is kept even when it gains too little to go on
    assert runs[0.99].hypotheses == 1 + 4
    assert runs[0.99].hypotheses <= runs[0.5].hypotheses < runs[0.0].hypotheses   # gain 0 goes on
    assert runs[0.0].energy <= runs[0.5].energy <= runs[0.99].energy
    with pytest.raises(ValueError, match="gain"):
        search_frame(model, camera, sil, model.pose(), gain=1.5, **kw)
