import numpy as np
import pytest

from silpose.engine import BodyModel, render_silhouette
from silpose.tracking.demo import DemoSource
from silpose.tracking.start import standing_poses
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
