"""Several calibrated videos as one source: matching, offsets, undistortion, errors."""

import cv2
import numpy as np
import pytest

from silpose.engine import Camera, save_calibration
from silpose.engine.calibration import CalibratedView
from silpose.errors import UserError
from silpose.tracking.views import open_views

W, H = 64, 48


def folder(path, values):
    path.mkdir()
    for k, v in enumerate(values):
        cv2.imwrite(str(path / f"{k:03d}.png"), np.full((H, W, 3), v, np.uint8))
    return path


@pytest.fixture
def rig(tmp_path):
    views = [CalibratedView(n, Camera.look_at((x, 1, 3), (0, 1, 0), width=W, height=H))
             for n, x in (("cam_a", -1), ("cam_b", 1))]
    save_calibration(tmp_path / "calib.toml", views)
    return tmp_path, views


def test_views_are_matched_by_name_and_shifted_by_their_offsets(rig):
    tmp, views = rig
    b = folder(tmp / "walk_cam_b", [10, 11, 12, 13])
    a = folder(tmp / "walk_cam_a", [20, 21, 22, 23])
    src = open_views([b, a], tmp / "calib.toml", offsets=[2, 0], start=0)
    assert src.view_names == ["cam_b", "cam_a"] and len(src) == 2
    frames = list(src)
    assert [[int(img[0, 0, 0]) for img in f.views] for f in frames] == [[12, 20], [13, 21]]
    assert frames[0].image is frames[0].views[0]
    for cam, view in zip(src.cameras, (views[1], views[0])):
        np.testing.assert_allclose(cam.K, view.camera.K)
        np.testing.assert_allclose(cam.t, view.camera.t, atol=1e-9)


def test_distortion_is_undone_once_per_view(tmp_path):
    cam = Camera(60.0, 60.0, 31.5, 23.5, W, H)
    dist = np.array([-0.25, 0.05, 0.0, 0.0, 0.0])
    img = np.zeros((H, W, 3), np.uint8)
    cv2.circle(img, (50, 10), 3, (255, 255, 255), -1)
    folder_path = tmp_path / "v"
    folder_path.mkdir()
    cv2.imwrite(str(folder_path / "0.png"), img)
    src = open_views([folder_path], [CalibratedView("v", cam, dist)])
    out = next(iter(src)).image
    expected = cv2.undistort(img, cam.K, dist)
    assert np.abs(out.astype(int) - expected.astype(int)).mean() < 2.0 and not np.array_equal(out, img)


def test_bad_rigs_are_one_line_errors(rig, tmp_path):
    tmp, _ = rig
    a = folder(tmp / "cam_a", [1, 2])
    b = folder(tmp / "cam_b", [1, 2])
    with pytest.raises(UserError, match="offsets"):
        open_views([a, b], tmp / "calib.toml", offsets=[1])
    with pytest.raises(UserError, match="no video"):
        open_views([], tmp / "calib.toml")
    with pytest.raises(UserError, match="no camera in the calibration matches"):
        open_views([a, folder(tmp / "other", [1])], tmp / "calib.toml")
    big = tmp / "big_cam_b"
    big.mkdir()
    cv2.imwrite(str(big / "000.png"), np.zeros((H * 2, W * 2, 3), np.uint8))
    with pytest.raises(UserError, match="calibration is 64x48"):
        open_views([a, big], tmp / "calib.toml")


def test_the_cli_needs_a_calibration_for_several_videos(rig, capsys):
    from silpose.tracking.cli import main

    tmp, _ = rig
    a, b = folder(tmp / "cam_a", [1]), folder(tmp / "cam_b", [1])
    assert main(["track", str(a), str(b), "-o", str(tmp / "run.mcap")]) == 2
    assert "need --calibration" in capsys.readouterr().err


def test_four_views_track_the_demo_better_than_its_first_view_alone(tmp_path):
    from silpose.engine import BodyModel
    from silpose.tracking.demo import DemoSource
    from silpose.tracking.run import track

    model = BodyModel.default()
    runs = {}
    for views in (1, 4):
        demo = DemoSource(frames=6, start=30, views=views)
        init = model.rest_pose()
        init[: model.n_joint] = demo.truth(30)[: model.n_joint]
        runs[views] = track(demo, tmp_path / f"demo{views}.mcap", init=init, images=False, progress=False)
    one, four = runs[1], runs[4]
    assert four.frames == one.frames == 6 and four.failures == 0
    assert four.joint_3d_mm < 0.8 * one.joint_3d_mm, (four.joint_3d_mm, one.joint_3d_mm)
