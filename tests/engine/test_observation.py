"""The fields a view's silhouette gives the terms: D on the silhouette's box against the whole image's."""

import numpy as np
import pytest

from silpose.engine import Camera
from silpose.engine.observation import FIELD_MARGIN, Observation
from silpose.kernels import distance_transform

CAMERA = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=160, height=120)


def _person():
    mask = np.zeros(CAMERA.shape, bool)
    mask[30:90, 70:84] = True                    # a torso and legs
    mask[20:30, 73:81] = True                    # a head
    mask[40:44, 56:98] = True                    # arms out
    return mask


def test_observation_rejects_bad_silhouettes():
    with pytest.raises(ValueError, match="bool"):
        Observation(CAMERA, np.zeros(CAMERA.shape, np.uint8))
    with pytest.raises(ValueError, match="camera is 160x120"):
        Observation(CAMERA, np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match="pixel_scale"):
        Observation(CAMERA, _person(), pixel_scale=0.0)


def test_the_distance_field_on_its_box_is_the_whole_images_there_and_an_upper_bound_beyond():
    mask = _person()
    whole = distance_transform(mask)
    field = Observation(CAMERA, mask).distance
    x0, y0 = field.origin
    h, w = field.values.shape
    # the silhouette's box (x 56..97, y 20..89) grown by the margin, clipped to the image
    assert (x0, y0) == (56 - FIELD_MARGIN, 0) and (w, h) == (42 + 2 * FIELD_MARGIN, CAMERA.height)
    ys, xs = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    points = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    value, _, _ = field.sample(points)
    inside = ((xs >= x0) & (xs < x0 + w) & (ys >= y0) & (ys < y0 + h)).ravel()
    np.testing.assert_allclose(value[inside], whole.ravel()[inside], atol=1e-4)
    assert np.all(value[~inside] >= whole.ravel()[~inside] - 1e-4)


def test_pixels_are_the_silhouettes():
    mask = _person()
    xy = Observation(CAMERA, mask).pixels
    assert len(xy) == mask.sum() and mask[xy[:, 1], xy[:, 0]].all()
