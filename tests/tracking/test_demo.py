"""The built-in demo: deterministic, its truth explains its frames, the walker stays in view."""

import cv2
import numpy as np
import pytest

from silpose.engine import BodyModel, render_silhouette
from silpose.engine.silhouette import extract_silhouette
from silpose.errors import UserError
from silpose.tracking.demo import DEMO_FRAMES, DemoSource
from silpose.tracking.sources import open_source


@pytest.fixture(scope="module")
def demo():
    return DemoSource(frames=4)


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_frames_are_deterministic_and_random_access(demo):
    first = [f.image for f in demo]
    again = [f.image for f in DemoSource(frames=4)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert np.array_equal(demo.frame(2).image, first[2])
    assert not np.array_equal(first[0], first[1])               # it moves (and the noise changes)
    other_seed = DemoSource(frames=1, seed=1)
    assert not np.array_equal(other_seed.frame(0).image, first[0])


def test_source_protocol_and_range():
    src = open_source(None, start=7, frames=3)
    assert isinstance(src, DemoSource)
    frames = list(src)
    assert [f.index for f in frames] == [7, 8, 9] and len(src) == 3
    assert frames[0].time_s == pytest.approx(7 / src.fps)
    assert frames[0].image.shape == (480, 640, 3) and frames[0].image.dtype == np.uint8
    assert src.size == (640, 480) and src.camera.shape == (480, 640)
    assert len(DemoSource()) == DEMO_FRAMES
    with pytest.raises(UserError, match="^start must") as info:
        DemoSource(start=-1)
    assert info.value.param == "start"


def test_truth_is_in_the_trackers_layout_with_another_shape(demo):
    tracker_model = BodyModel.default()
    x = demo.truth(0)
    assert demo.model.param_names == tracker_model.param_names
    tracker_model.check(x)                                       # within every limit
    shape = tracker_model.shape_slice
    widths = x[shape].reshape(-1, 9)[:, [0, 2]] / tracker_model.rest_pose()[shape].reshape(-1, 9)[:, [0, 2]]
    assert np.all(np.abs(widths - 1) >= 0.0599) and np.all(np.abs(widths - 1) <= 0.1001)
    left = [i for i, p in enumerate(tracker_model.parts) if p.name.startswith("l_")]
    right = [tracker_model.part_index["r_" + tracker_model.parts[i].name[2:]] for i in left]
    np.testing.assert_allclose(widths[left], widths[right])     # a symmetric person
    assert demo.model.n_nodes > tracker_model.n_nodes
    assert np.allclose(demo.truth_joints(3), demo.model.joint_positions(demo.truth(3)))


def test_truth_rendered_with_the_demo_model_explains_the_frame(demo):
    """Outside the true silhouette the frame is the background plus noise; inside it is not."""
    for f in demo:
        mask = render_silhouette(demo.model, demo.truth(f.index), demo.camera).view(np.uint8)
        kernel = np.ones((5, 5), np.uint8)
        outside = cv2.dilate(mask, kernel) == 0
        inside = cv2.erode(mask, kernel) == 1
        diff = np.linalg.norm(f.image.astype(float) - demo.background.astype(float), axis=2)
        assert diff[outside].mean() < 8.0                        # noise sigma 3 per channel, flicker 2 %
        assert np.mean(diff[inside] > 30) > 0.98
        assert inside.sum() > 2000


def test_background_subtraction_recovers_the_true_silhouette(demo):
    for index in (0, 3):
        truth = render_silhouette(demo.model, demo.truth(index), demo.camera)
        mask = extract_silhouette(demo.frame(index).image, demo.background)
        assert iou(mask, truth) >= 0.9


def test_walker_stays_in_view_turning():
    src = DemoSource()
    cam = src.camera
    headings = []
    for i in range(len(src)):
        proj = cam.project(src.truth_joints(i))
        assert proj.in_front.all()
        assert np.all((proj.xy >= 10) & (proj.xy <= np.array([cam.width, cam.height]) - 10)), i
        headings.append(src.truth(i)[src.model.index["root_ry"]])
    turn = np.degrees(np.diff(headings))
    assert np.degrees(headings[0]) == pytest.approx(90.0)
    assert np.all(turn > 0) and np.all(turn < 1.5)               # slowly and smoothly
    assert np.degrees(headings[-1] - headings[0]) > 120
