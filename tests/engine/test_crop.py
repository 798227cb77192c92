"""A mask's box and its pixels against numpy's whole-frame answers."""

import numpy as np
import pytest

from silpose.engine import crop


@pytest.mark.parametrize("seed", range(5))
def test_pixels_are_numpys_nonzero_and_the_box_holds_them(seed):
    rng = np.random.default_rng(seed)
    mask = np.zeros((60, 80), bool)
    y, x = rng.integers(0, 50), rng.integers(0, 70)
    mask[y:y + 10, x:x + 10] = rng.random((10, 10)) < 0.3
    ys, xs = crop.pixels(mask)
    want = np.nonzero(mask)
    np.testing.assert_array_equal(ys, want[0])
    np.testing.assert_array_equal(xs, want[1])
    if ys.size:
        rows, cols = crop.box(mask, 3, even=True)
        assert rows.start % 2 == 0 and cols.start % 2 == 0
        assert mask[rows, cols].sum() == mask.sum()
        assert rows.start <= max(ys.min() - 3, 0) + 1 and rows.stop >= ys.max() + 1


def test_an_empty_mask_has_no_box_and_no_pixels():
    empty = np.zeros((4, 4), bool)
    assert crop.box(empty) is None and all(a.size == 0 for a in crop.pixels(empty))
