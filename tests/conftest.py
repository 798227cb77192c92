"""One Taichi initialisation shared by the whole suite (CPU unless SILPOSE_ARCH says)."""

import os

import numpy as np
import pytest
from hypothesis import settings

from silpose.kernels import runtime

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=25, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

runtime.init()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
