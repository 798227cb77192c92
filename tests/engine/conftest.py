"""Fixtures of the batched-fit and search tests: a coarse body and a small camera."""

import pytest

from silpose.engine import BodyModel, Camera


@pytest.fixture(scope="module")
def model():
    """The default body on a coarse mesh (8 rings, 12 segments), quick to fit."""
    return BodyModel.default(8, 12)


@pytest.fixture(scope="module")
def camera():
    """A 240×180 camera 4 m in front of the body."""
    return Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=240, height=180)
