"""Body size: a body 10 % taller than the default, found from silhouettes of several frames."""

import numpy as np

from silpose.engine import BodyModel, Camera, render_silhouette
from silpose.engine.body_size import estimate_body_size, scaled_body


def _frames(truth_model, truth_rest, model, camera, n=6):
    masks, poses = [], []
    j = model.joint_mask
    for k in range(n):
        phi = 2 * np.pi * k / n
        angles = dict(root_tx=-0.8 + 0.3 * k, root_tz=-0.5 * np.cos(phi), root_ry=1.3,
                      l_hip_x=0.35 * np.sin(phi), r_hip_x=-0.35 * np.sin(phi), l_knee=0.3 + 0.2 * np.cos(phi))
        x = truth_model.pose(truth_rest, **angles)
        x[truth_model.index["root_ty"]] -= truth_model.mesh(x).vertices[:, 1].min()
        masks.append(render_silhouette(truth_model, x, camera))
        guess = x.copy()
        guess[~j] = model.rest_pose()[~j]
        guess[model.index["root_tz"]] += 0.4                 # a pose estimate off in depth
        guess[model.index["l_knee"]] += 0.1                  # and in a joint
        poses.append(guess)
    return masks, poses


def test_taller_body_within_3_percent():
    model = BodyModel.default(rings=8, segments=12)
    camera = Camera.look_at((0, 2.0, 5.0), (0, 0.9, 0), width=320, height=240, fov_y_deg=50)
    tall, rest = scaled_body(model, 1.10)
    masks, poses = _frames(tall, rest, model, camera)
    size = estimate_body_size(model, camera, masks, poses)
    assert abs(size.height_scale - 1.10) < 0.03 * 1.10
    assert abs(size.width_scale - 1.0) < 0.05
    h0 = float(np.ptp(model.mesh(model.rest_pose()).vertices[:, 1]))
    assert abs(size.height_m - 1.10 * h0) < 0.03 * 1.10 * h0


def test_broader_body_width():
    model = BodyModel.default(rings=8, segments=12)
    camera = Camera.look_at((0, 2.0, 5.0), (0, 0.9, 0), width=320, height=240, fov_y_deg=50)
    broad, rest = scaled_body(model, 1.0, 1.15)
    size = estimate_body_size(model, camera, *_frames(broad, rest, model, camera))
    assert abs(size.height_scale - 1.0) < 0.03 and size.width_scale > 1.07


def test_scaled_body_is_taller_by_the_factor():
    model = BodyModel.default(rings=6, segments=8)
    big, rest = scaled_body(model, 0.9)
    tall = lambda m, x: np.ptp(m.mesh(x).vertices[:, 1])    # noqa: E731
    assert np.isclose(tall(big, rest), 0.9 * tall(model, model.rest_pose()), rtol=0.01)
