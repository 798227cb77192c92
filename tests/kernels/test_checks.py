import numpy as np
import pytest

from silpose.kernels.checks import bool_mask, real_array, triangle_indices


def test_real_array_converts_and_names_the_problem():
    out = real_array([[1, 2], [3, 4]], "xy", (None, 2))
    assert out.dtype == np.float64 and out.flags.c_contiguous and out.shape == (2, 2)
    assert real_array(np.ones(3, np.float64), "w", (3,), dtype=np.float32).dtype == np.float32
    with pytest.raises(ValueError, match=r"xy must have shape \(\*, 2\), got \(2, 3\)"):
        real_array(np.zeros((2, 3)), "xy", (None, 2))
    with pytest.raises(ValueError, match="w must be real numbers"):
        real_array(np.ones(3, complex), "w", (3,))
    with pytest.raises(ValueError, match="w contains NaN"):
        real_array([1.0, np.inf, 0.0], "w", (3,))
    assert np.isnan(real_array([np.nan], "w", (1,), finite=False)).all()


def test_bool_mask_and_triangle_indices():
    mask = np.zeros((2, 3), bool)
    assert bool_mask(mask) is mask
    for bad in (np.zeros((2, 3)), [[True]], np.zeros(3, bool), np.zeros((0, 3), bool)):
        with pytest.raises(ValueError, match="seeds must be"):
            bool_mask(bad, "seeds")
    assert triangle_indices([[0, 1, 2]], 3).dtype == np.int32
    for dtype in (np.int32, np.int64, np.int16):
        for bad in ([[0, 1, 3]], [[0, -1, 2]]):
            with pytest.raises(ValueError, match="outside"):
                triangle_indices(np.array(bad, dtype), 3)
    with pytest.raises(ValueError, match="outside"):
        triangle_indices(np.array([[0, 1, 2**32 + 1]]), 3)   # would wrap to 1 as int32
    with pytest.raises(ValueError, match="integer"):
        triangle_indices([[0.0, 1, 2]], 3)
