"""Self-calibration from a walker: a raised, tilted camera found from head and foot points."""

import math

import numpy as np
import pytest

from silpose.data import another_body
from silpose.engine import Camera, render_silhouette
from silpose.engine.selfcalib import calibrate_from_walker, head_foot


def _walk(model, rest, n):
    """A walker crossing the floor diagonally (5 m of depth), legs and arms swinging, feet down."""
    out = []
    for k in range(n):
        s, phi = k / n, 2 * math.pi * 0.8 * k / 10
        x = model.pose(rest, root_tx=-1.5 + 3.0 * s, root_tz=-4 + 5.0 * s, root_ry=math.atan2(3.0, 5.0),
                       l_hip_x=0.35 * math.sin(phi), r_hip_x=-0.35 * math.sin(phi),
                       l_shoulder_x=-0.3 * math.sin(phi), r_shoulder_x=0.3 * math.sin(phi))
        x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()
        out.append(x)
    return out


@pytest.mark.parametrize("eye,target,fov", [((0, 3.0, 6.0), (0, 0.6, -1.0), 45),
                                            ((0, 2.5, 7.0), (0, 1.0, -1.0), 60)])
def test_raised_tilted_camera_from_walker(eye, target, fov):
    model, rest = another_body(3, rings=8, segments=12)
    camera = Camera.look_at(eye, target, width=320, height=240, fov_y_deg=fov)
    poses = _walk(model, rest, 30)
    points = [head_foot(render_silhouette(model, x, camera)) for x in poses]
    stature = float(np.mean([np.ptp(model.mesh(x).vertices[:, 1]) for x in poses]))
    est = calibrate_from_walker([p[0] for p in points], [p[1] for p in points], 320, 240,
                                person_height=stature)
    true_tilt = math.degrees(math.asin(-camera.R[2][1]))
    assert abs(est.height_m - camera.center[1]) < 0.10 * camera.center[1]
    assert abs(est.tilt_deg - true_tilt) < 3.0
    assert est.rms_px < 3.0 and est.frames == len(poses)


def test_too_few_frames():
    with pytest.raises(ValueError, match="at least 4"):
        calibrate_from_walker([[1, 2]], [[1, 9]], 10, 10)
