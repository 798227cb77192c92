"""Frame sources: videos, folders of images, the demo hook, and their errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from silpose.errors import UserError
from silpose.tracking.sources import FOLDER_FPS, open_source

W, H = 64, 48


def frame_image(i: int) -> np.ndarray:
    """A frame whose brightness encodes its index (survives lossy compression)."""
    img = np.full((H, W, 3), 10 + 20 * i, np.uint8)
    img[:, : W // 4] = 0
    return img


def index_of(img: np.ndarray) -> int:
    return int(round((float(img[:, W // 2 :].mean()) - 10) / 20))


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (W, H))
    assert writer.isOpened()
    for i in range(12):
        writer.write(frame_image(i))
    writer.release()
    return path


def test_video_reads_back_with_count_size_and_times(video):
    src = open_source(video)
    frames = list(src)
    assert (len(src), len(frames), src.size, src.fps, src.name) == (12, 12, (W, H), 10.0, "clip.mp4")
    assert [f.index for f in frames] == list(range(12))
    assert [index_of(f.image) for f in frames] == list(range(12))
    assert frames[3].time_s == pytest.approx(0.3)
    assert all(f.image.shape == (H, W, 3) and f.image.dtype == np.uint8 for f in frames)
    assert len(list(src)) == 12  # iterable again


def test_video_range(video):
    src = open_source(video, start=5, frames=4)
    frames = list(src)
    assert len(src) == 4
    assert [f.index for f in frames] == [5, 6, 7, 8]
    assert [index_of(f.image) for f in frames] == [5, 6, 7, 8]
    assert frames[0].time_s == pytest.approx(0.5)
    assert [f.index for f in open_source(video, start=10, frames=5)] == [10, 11]


def test_folder_natural_order_and_range(tmp_path):
    for i in (10, 2, 1, 33):
        cv2.imwrite(str(tmp_path / f"frame{i}.png"), frame_image(i % 12))
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_source(tmp_path)
    assert [f.name for f in src.files] == ["frame1.png", "frame2.png", "frame10.png", "frame33.png"]
    frames = list(src)
    assert [index_of(f.image) for f in frames] == [1, 2, 10, 9]
    assert (len(src), src.size, src.fps) == (4, (W, H), FOLDER_FPS)
    assert frames[2].time_s == pytest.approx(2 / FOLDER_FPS)
    assert [f.index for f in open_source(tmp_path, start=1, frames=2)] == [1, 2]


def one_line_error(fn, match: str) -> str:
    with pytest.raises(UserError, match=match) as info:
        fn()
    msg = str(info.value)
    assert msg and "\n" not in msg
    return msg


def test_errors_are_one_line(tmp_path, video):
    one_line_error(lambda: open_source(tmp_path / "nope.mp4"), "no such file")
    fake = tmp_path / "fake.mp4"
    fake.write_text("this is not a video\n")
    one_line_error(lambda: open_source(fake), "cannot (open|read)")
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(lambda: open_source(empty), "is empty")
    texts = tmp_path / "texts"
    texts.mkdir()
    (texts / "a.txt").write_text("a")
    one_line_error(lambda: open_source(texts), "no images")
    one_line_error(lambda: open_source(video, start=12), "beyond the end")
    one_line_error(lambda: open_source(texts.parent / "empty", start=-1), "^start must")
    one_line_error(lambda: open_source(video, frames=0), "^frames must")


def test_folder_size_change_names_the_file(tmp_path):
    cv2.imwrite(str(tmp_path / "f1.png"), frame_image(0))
    cv2.imwrite(str(tmp_path / "f2.png"), np.zeros((H + 2, W, 3), np.uint8))
    src = open_source(tmp_path)
    assert "f2.png" in one_line_error(lambda: list(src), "is 64x50")
    assert "beyond" in one_line_error(lambda: open_source(tmp_path, start=2), "^start 2")


def test_demo_missing_or_present():
    try:
        import silpose.tracking.demo  # noqa: F401
    except ModuleNotFoundError:
        one_line_error(lambda: open_source(None), "built-in demo not available")
    else:
        src = open_source(None, frames=2)
        assert [f.index for f in src] == [0, 1]


def test_the_cli_names_the_flag_where_the_library_names_the_parameter(tmp_path, capsys):
    from silpose.tracking.cli import main

    assert main(["track", "-o", str(tmp_path / "run.mcap"), "--start", "-3"]) == 2
    assert capsys.readouterr().err.strip() == "silpose: error: --start must be a whole number >= 0, got -3"
