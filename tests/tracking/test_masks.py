"""The user's masks: MaskSource pairs one mask per frame; a mask-folder run matches the video run."""

import cv2
import numpy as np
import pytest

from silpose.engine.silhouette import foreground
from silpose.errors import UserError
from silpose.tracking.demo import DemoSource
from silpose.tracking.log import read_log
from silpose.tracking.run import track
from silpose.tracking.sources import FolderSource, MaskSource


def _write_masks(folder, masks, names):
    folder.mkdir()
    for mask, name in zip(masks, names):
        cv2.imwrite(str(folder / name), mask.astype(np.uint8) * 255)


def test_pairs_by_name_in_a_folder_and_by_order_otherwise(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in (3, 1, 2):                                          # a folder of frames, any order on disk
        cv2.imwrite(str(frames / f"f{k}.png"), np.full((8, 10, 3), k, np.uint8))
    masks = [np.eye(8, 10, k, dtype=bool) for k in range(3)]
    _write_masks(tmp_path / "named", masks, ["f3.png", "f1.png", "f2.png"])
    got = {f.image[0, 0, 0]: f.mask for f in MaskSource(FolderSource(frames, start=1), tmp_path / "named")}
    assert set(got) == {2, 3}
    assert np.array_equal(got[2], masks[2]) and np.array_equal(got[3], masks[0])   # same names
    _write_masks(tmp_path / "ordered", masks, ["m0.png", "m1.png", "m2.png"])
    demo = DemoSource(frames=2, width=10, height=8, start=1)
    got = [f.mask for f in MaskSource(demo, tmp_path / "ordered")]
    assert [np.array_equal(g, m) for g, m in zip(got, masks[1:])] == [True, True]  # frame k, mask k


def test_bad_masks_are_one_line_errors(tmp_path):
    with pytest.raises(UserError, match="masks must be a folder"):
        MaskSource(DemoSource(frames=1, width=10, height=8), tmp_path / "nowhere")
    _write_masks(tmp_path / "small", [np.ones((4, 4), bool)], ["m0.png"])
    with pytest.raises(UserError, match="is 4x4, the frames 10x8"):
        list(MaskSource(DemoSource(frames=1, width=10, height=8), tmp_path / "small"))


def test_mask_folder_run_matches_the_video_run(tmp_path):
    demo = DemoSource(frames=3, width=160, height=120)
    raw = [foreground(f.image, demo.background) for f in demo]   # what the run's extraction starts from
    _write_masks(tmp_path / "masks", raw, [f"{k:03d}.png" for k in range(3)])
    track(demo, tmp_path / "video.mcap", progress=False, images=False)
    track(MaskSource(demo, tmp_path / "masks"), tmp_path / "masks.mcap", progress=False, images=False)
    video, masks = ([f.fit for f in read_log(tmp_path / name)] for name in ("video.mcap", "masks.mcap"))
    assert len(video) == len(masks) == 3
    for a, b in zip(video, masks):
        assert a["status"] == b["status"] and a["identity"]["state"] == b["identity"]["state"]
        assert np.allclose(a["params"], b["params"], atol=1e-9)
