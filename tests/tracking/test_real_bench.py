"""The ``real`` bench suite says so, and skips, when the footage is not installed."""

import cv2
import numpy as np

from silpose.tracking.benchmarks import real


def test_real_suite_skips_without_the_footage(monkeypatch, tmp_path):
    monkeypatch.setenv("SILPOSE_VTEST", str(tmp_path / "missing.avi"))
    rows = real.bench_real(quick=True)
    assert len(rows) == 1 and rows[0].median_ms is None
    assert rows[0].note.startswith("skipped:") and "apt-get install opencv-doc" in rows[0].note


def _crossing(path):
    """A light-blue walker going right (the chosen person) and a bigger one in black going left
    in front of it, over a grey floor; the black one hides it wholly at frames 22-23. Both have
    left by frame 40 and the video goes on empty to 80, so that its median is the floor."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for k in range(80):
        image = np.full((240, 320, 3), 128, np.uint8)
        if k >= 40:
            writer.write(image)
            continue
        x = 40 + 4 * k
        image[100:130, x:x + 20], image[130:160, x:x + 20] = (230, 200, 150), (150, 80, 40)
        y = 260 - 6 * k
        image[100:160, y:y + 30] = (20, 20, 20)
        writer.write(image)
    writer.release()


def test_the_judge_says_unseen_behind_someone_and_finds_the_person_again(tmp_path):
    """The judge's own reference follows the chosen person, not the one who hid them."""
    video = tmp_path / "crossing.avi"
    _crossing(video)
    truth = real.reference(video, (38, 98, 24, 64), 0, 40)
    assert truth.states[:15] == ["alone"] * 15
    assert truth.states[22] == truth.states[23] == "unseen"
    for k in (30, 39):                          # apart again: on the light-blue one, not the black one
        ys, xs = np.nonzero(truth.masks[k])
        assert truth.states[k] == "alone" and abs(xs.mean() - (50 + 4 * k)) < 3
        assert truth.others[k][:, 260 - 6 * k:290 - 6 * k].any()
    hidden = real.score([truth.others[22]], real.Reference(truth.masks[22:23], ["unseen"], truth.others[22:23]))
    assert hidden["on_someone_else"] == [True] and hidden["ious"] == [None]


def test_hold_out_subjects_are_the_biggest_person_shaped_blob(tmp_path):
    video = tmp_path / "crossing.avi"
    _crossing(video)
    (roi, start), = real.hold_out_subjects(video, (0,))
    assert start == 0 and all(abs(a - b) <= 2 for a, b in zip(roi, (260, 100, 30, 60)))   # the black walker
    assert real.hold_out_subjects(video, (60,)) == []                                      # nobody left


def _passing_a_pair(path):
    """A light-blue walker going right (the chosen person) passes in front of two people in black
    standing side by side (one blob twice its size, drifting left): the three are one blob at
    frames 29-40, then the walker goes on alone while the pair stays one blob. The video goes on
    empty to frame 120, so that its median is the floor."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for k in range(120):
        image = np.full((240, 320, 3), 128, np.uint8)
        if k < 56:
            image[104:164, 200 - k:244 - k] = (20, 20, 20)
            x = 40 + 4 * k
            image[100:130, x:x + 20], image[130:160, x:x + 20] = (230, 200, 150), (150, 80, 40)
        writer.write(image)
    writer.release()


def test_the_judge_follows_the_person_out_of_a_merge_that_splits_into_pieces(tmp_path):
    """When the merge splits into the person and a pair of others still one blob, the judge keeps
    the person, not the bigger piece that overlaps the merge most."""
    video = tmp_path / "pair.avi"
    _passing_a_pair(video)
    truth = real.reference(video, (38, 98, 24, 64), 0, 56)
    assert truth.states[:25] == ["alone"] * 25 and truth.states[35] == "merged"
    for k in (46, 50, 55):
        ys, xs = np.nonzero(truth.masks[k])
        assert truth.states[k] == "alone" and abs(xs.mean() - (50 + 4 * k)) < 3
