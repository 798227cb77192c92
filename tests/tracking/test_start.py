import numpy as np
import pytest

from silpose.engine import BodyModel, render_silhouette
from silpose.tracking.demo import DemoSource
from silpose.tracking.start import nearest_to_rays, standing_poses
from silpose.tracking.tracker import TrackerConfig

MODEL = BodyModel.default()


def test_automatic_start_stands_the_body_where_the_silhouette_meets_the_floor():
    demo = DemoSource(frames=1)
    cfg = TrackerConfig()
    mask = render_silhouette(demo.model, demo.truth(0), demo.camera)
    cands = standing_poses(MODEL, demo.camera, mask, headings_deg=cfg.start_headings_deg,
                           arms_deg=cfg.start_arms_deg)
    assert len(cands) == len(cfg.start_headings_deg) * 3 * (1 + len(cfg.start_arms_deg))
    true_root = demo.truth(0)[:3]
    for x in cands:
        MODEL.check(x)
        assert np.hypot(*(x[[0, 2]] - true_root[[0, 2]])) < 0.15
        assert MODEL.mesh(x).vertices[:, 1].min() == pytest.approx(0.0, abs=0.02)  # on the floor
    headings = sorted({round(np.degrees(x[MODEL.index["root_ry"]])) for x in cands})
    assert headings == sorted(round(h) for h in cfg.start_headings_deg)


def test_the_candidates_keep_the_given_body_shape():
    demo = DemoSource(frames=1)
    mask = render_silhouette(demo.model, demo.truth(0), demo.camera)
    rest = MODEL.pose(MODEL.rest_pose(), **{"chest.a1": MODEL.rest_pose()[MODEL.index["chest.a1"]] * 1.2})
    shape = ~MODEL.joint_mask
    for x in standing_poses(MODEL, demo.camera, mask, rest, headings_deg=(0,), arms_deg=()):
        assert np.allclose(x[shape], np.clip(rest, *MODEL.limits)[shape])


def test_with_several_views_the_body_stands_below_the_point_nearest_every_view():
    """Four calibrated views place the candidates by triangulation: within 5 cm of the truth, where
    the first view's feet pixel alone is 12 cm off in this frame."""
    demo = DemoSource(frames=1, views=4)
    truth = demo.truth(0)
    masks = [render_silhouette(demo.model, truth, c) for c in demo.cameras]
    off = lambda x: float(np.hypot(*(x[[0, 2]] - truth[[0, 2]])))          # noqa: E731
    several = standing_poses(MODEL, demo.cameras, masks, headings_deg=(0,), arms_deg=())
    one = standing_poses(MODEL, demo.cameras[0], masks[0], headings_deg=(0,), arms_deg=())
    assert off(several[0]) < 0.05 and off(one[0]) > off(several[0])


def test_nearest_to_rays_is_the_least_squares_point():
    rng = np.random.default_rng(0)
    point = np.array([0.3, 1.1, -0.4])
    origins = rng.normal(size=(5, 3)) * 4
    directions = point - origins + rng.normal(size=(5, 3)) * 0.01
    found = nearest_to_rays(origins, directions)
    # the gradient of the summed squared distances vanishes there (checked numerically)
    def cost(p):
        d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
        r = (p - origins) - ((p - origins) * d).sum(axis=1, keepdims=True) * d
        return float((r ** 2).sum())
    grad = [(cost(found + e) - cost(found - e)) / 2e-6 for e in np.eye(3) * 1e-6]
    assert np.allclose(grad, 0.0, atol=1e-6) and np.linalg.norm(found - point) < 0.05
