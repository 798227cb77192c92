"""A run with no camera calibrates one from the walker; --save-camera writes it."""

import json
import math

import cv2
import numpy as np
import pytest

from silpose.data import another_body
from silpose.engine import Camera, draw_model
from silpose.tracking.run import open_run
from silpose.tracking.sources import FolderSource
from silpose.tracking.walker import whole_source


def _folder(tmp_path, camera, n=30):
    """A walker crossing a violet floor diagonally, seen by ``camera``, as a folder of frames.

    Violet: no part colour of draw_model's has that hue, so no part reads as a shadow of it.
    """
    model, rest = another_body(2, rings=8, segments=12)
    folder = tmp_path / "walk"
    folder.mkdir()
    background = np.full((camera.height, camera.width, 3), (150, 105, 145), np.uint8)
    statures = []
    for k in range(n):
        s, phi = k / n, 2 * math.pi * 0.8 * k / 10
        x = model.pose(rest, root_tx=-1.5 + 3.0 * s, root_tz=-2.5 + 4.5 * s, root_ry=math.atan2(3.0, 4.5),
                       l_hip_x=0.35 * math.sin(phi), r_hip_x=-0.35 * math.sin(phi))
        x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()
        statures.append(np.ptp(model.mesh(x).vertices[:, 1]))
        cv2.imwrite(str(folder / f"{k:03d}.png"), draw_model(model, x, camera, background=background))
    return folder, float(np.mean(statures))


def test_run_without_camera_calibrates_from_the_walker(tmp_path):
    camera = Camera.look_at((0, 3.0, 6.0), (0, 0.6, -1.0), width=320, height=240, fov_y_deg=45)
    folder, _ = _folder(tmp_path, camera)
    source = FolderSource(folder, frames=5)                        # the window tracked: 5 frames
    assert len(whole_source(source)) == 30                         # the background and the walk: all 30
    run = open_run(source, roi=(0, 0, 320, 240))
    calib = run.metadata["run"]["self_calibration"]
    true_tilt = math.degrees(math.asin(-camera.R[2][1]))
    # the accuracy is test_selfcalib's; here: the run found this camera from the frames it
    # extracted itself, the walker taken as tall as the tracker's model (1.84 m, the walker 1.84)
    assert abs(calib["height_m"] - 3.0) < 0.10 * 3.0 and abs(calib["tilt_deg"] - true_tilt) < 5.0
    assert calib["frames"] >= 25                                   # the walker alone in most frames
    assert "whole source" in run.metadata["run"]["background"]


def test_save_camera_writes_the_runs_camera_and_never_replaces_a_file(tmp_path):
    from silpose.errors import UserError
    from silpose.tracking.run import track

    camera = Camera.look_at((0, 3.0, 6.0), (0, 0.6, -1.0), width=320, height=240, fov_y_deg=45)
    folder, _ = _folder(tmp_path, camera)
    saved = tmp_path / "cam.json"
    saved.write_text("precious")
    with pytest.raises(UserError, match="exists"):
        track(FolderSource(folder, frames=1), tmp_path / "a.mcap", roi=(0, 0, 320, 240), images=False,
              progress=False, save_camera=saved)
    assert saved.read_text() == "precious" and not (tmp_path / "a.mcap").exists()
    saved.unlink()
    track(FolderSource(folder, frames=1), tmp_path / "b.mcap", roi=(0, 0, 320, 240), images=False,
          progress=False, save_camera=saved)
    assert json.loads(saved.read_text())["width"] == 320
