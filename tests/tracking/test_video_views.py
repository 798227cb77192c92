"""Four videos of a 4-view mocap run, with its cameras as a TOML calibration and its empty rooms as
background images, track through the video path (the CLI) to the mocap run's own poses."""

import cv2
import numpy as np
import pytest

from silpose.engine import BodyModel
from silpose.errors import UserError
from silpose.tracking.benchmarks.video_views import export_views, joint_differences, logged_joints
from silpose.tracking.cli import main
from silpose.tracking.mocap import MocapSource
from silpose.tracking.run import open_run, track
from silpose.tracking.views import open_views

FRAMES, W, H = 4, 240, 180
MODEL = BodyModel.default()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The mocap source, its rig's files, a start pose file and the mocap run's log."""
    tmp = tmp_path_factory.mktemp("rig")
    source = MocapSource("walk", 4, frames=FRAMES, width=W, height=H)
    videos, calibration, backgrounds = export_views(source, tmp)
    init = MODEL.rest_pose()
    init[: MODEL.n_joint] = source.truth(0)[: MODEL.n_joint]   # skips the slow automatic start
    MODEL.save_pose(tmp / "init.json", init)
    track(source, tmp / "mocap.mcap", init=tmp / "init.json", images=False, progress=False)
    return source, videos, calibration, backgrounds, tmp


def test_the_videos_hold_the_mocap_frames_exactly(rig):
    source, videos, calibration, _, _ = rig
    played = open_views(videos, calibration)
    assert played.view_names == ["view0", "view1", "view2", "view3"] and len(played) == FRAMES
    for ours, theirs in zip(played, source):
        assert ours.index == theirs.index
        for a, b in zip(ours.views, theirs.views):
            np.testing.assert_array_equal(a, b)                 # FFV1 is lossless
    for cam, back in zip(source.cameras, played.cameras):       # the TOML round trip
        np.testing.assert_allclose(back.K, cam.K)
        np.testing.assert_allclose(back.R, cam.R, atol=1e-12)
        np.testing.assert_allclose(back.t, cam.t, atol=1e-12)


def test_backgrounds_are_given_one_per_view_in_order(rig):
    source, videos, calibration, backgrounds, _ = rig
    run = open_run(open_views(videos[::-1], calibration), background=backgrounds[::-1])
    assert run.views == ["view3", "view2", "view1", "view0"] and run.metadata["run"]["background"] == "given"
    for extractor, room in zip(run.tracker.extractors, source.backgrounds[::-1]):
        np.testing.assert_array_equal(extractor.background, room)


def test_four_videos_track_to_the_mocap_runs_poses(rig, capsys):
    source, videos, calibration, backgrounds, tmp = rig
    out = tmp / "video.mcap"
    flags = [a for b in backgrounds for a in ("--background", str(b))]
    assert main(["track", *map(str, videos), "--calibration", str(calibration), *flags,
                 "--init", str(tmp / "init.json"), "--no-images", "-o", str(out)]) == 0
    assert f"{FRAMES} frames" in capsys.readouterr().out
    names = [p.joint for p in MODEL.parts]
    mocap, video = logged_joints(tmp / "mocap.mcap"), logged_joints(out)
    assert sorted(mocap) == list(range(FRAMES)) and all(set(names) <= set(j) for j in mocap.values())
    d = joint_differences(mocap, video, names)
    assert d.mean() <= 20.0, f"mean joint difference {d.mean():.1f} mm, max {d.max():.1f} mm"


def test_a_background_count_that_is_not_the_views_is_one_line(rig, capsys):
    _, videos, calibration, backgrounds, tmp = rig
    out = tmp / "wrong.mcap"
    flags = [a for b in backgrounds[:2] for a in ("--background", str(b))]
    assert main(["track", *map(str, videos), "--calibration", str(calibration), *flags, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == "silpose: error: 2 background images for 4 views: one per view, in their order\n"
    assert not out.exists()
    with pytest.raises(UserError, match="1 background image for 4 views"):
        track(open_views(videos, calibration), out, background=backgrounds[0], progress=False)
    small = tmp / "small.png"
    cv2.imwrite(str(small), np.zeros((H // 2, W // 2, 3), np.uint8))
    with pytest.raises(UserError, match=f"background of view 'view2' is {W // 2}x{H // 2}, the frames {W}x{H}"):
        track(open_views(videos, calibration), out, background=[*backgrounds[:2], small, backgrounds[3]],
              progress=False)
    assert not out.exists()


def test_one_video_takes_one_background_as_before(tmp_path, capsys):
    folder = tmp_path / "video"
    folder.mkdir()
    for k in range(2):
        cv2.imwrite(str(folder / f"{k}.png"), np.full((48, 64, 3), 90, np.uint8))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((24, 32, 3), np.uint8))
    out = tmp_path / "run.mcap"
    assert main(["track", str(folder), "--background", str(small), "-o", str(out)]) == 2
    assert capsys.readouterr().err == "silpose: error: --background is 32x24, the frames 64x48\n"
    assert main(["track", str(folder), "--background", str(small), "--background", str(small),
                 "-o", str(out)]) == 2
    assert capsys.readouterr().err == ("silpose: error: 2 background images for 1 view: one per view, "
                                       "in their order\n")
    assert not out.exists()
