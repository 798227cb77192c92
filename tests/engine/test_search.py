"""search_frame: the starts of :mod:`silpose.engine.hypotheses` around a fit, refined in batches."""

import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, fit_frame, iou, render_silhouette, search_frame
from silpose.engine import search
from silpose.engine.observation import Observation

from silpose.engine.search import half_resolution, held_fit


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
