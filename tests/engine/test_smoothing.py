"""Skeleton-based smoothing: skeletons of known shapes, pruning, re-inflation, edge cases."""

import cv2
import numpy as np
import pytest
import scipy.ndimage as ndi
from hypothesis import given
from hypothesis import strategies as st

from silpose.engine.smoothing import skeleton_smoothing, smooth_silhouette, smoothing_panel
from silpose.kernels import border
from silpose.data import noisy, person_mask


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def disk(shape, centre, radius):
    ii, jj = np.indices(shape)
    return np.hypot(ii - centre[0], jj - centre[1]) <= radius


@pytest.fixture(scope="module")
def person():
    return person_mask(240, 320)


def test_disk_skeleton_is_its_centre_and_inflates_back():
    mask = disk((100, 100), (50, 47), 30)
    r = skeleton_smoothing(mask, 20.0)
    ii, jj = np.nonzero(r.pruned)
    assert ii.size > 0 and np.hypot(ii - 50, jj - 47).max() <= 3
    assert iou(r.smoothed, mask) >= 0.98
    assert not (r.smoothed & ~mask).any()


def test_rectangle_pruned_skeleton_is_its_medial_segment():
    mask = np.zeros((60, 140), bool)
    mask[15:46, 20:121] = True  # 31 x 101, medial segment on row 30 from col ~35 to ~105
    r = skeleton_smoothing(mask, 45.0)
    ii, jj = np.nonzero(r.pruned)
    assert np.abs(ii - 30).max() <= 1
    assert jj.min() >= 20 + 15 - 3 and jj.max() <= 120 - 15 + 3
    covered = np.isin(np.arange(40, 101), jj)
    assert covered.all()


def test_distance_is_distance_to_background(person):
    r = skeleton_smoothing(person)
    np.testing.assert_allclose(r.distance, ndi.distance_transform_edt(person), atol=1.0)
    assert r.distance.dtype == np.float32


def limb_points(height, width, back=12):
    """Points ``back`` px inside the tip of each limb of :func:`person_mask`."""
    s, cx = height / 480.0, width / 2.0
    limbs = [((-35, 160), (-120, 255)), ((35, 160), (110, 75)),
             ((-22, 285), (-55, 445)), ((22, 285), (60, 445))]
    pts = []
    for (ax, ay), (bx, by) in limbs:
        a, b = np.array([cx + ax * s, ay * s]), np.array([cx + bx * s, by * s])
        p = b + back * s * (a - b) / np.linalg.norm(a - b)
        pts.append((int(round(p[1])), int(round(p[0]))))
    return pts


def with_spurs(mask, length, count=25, seed=1):
    """``mask`` with ``count`` 1-px spurs of ``length`` px along the outward normal."""
    out = mask.copy()
    gy, gx = np.gradient(ndi.gaussian_filter(mask.astype(float), 3.0))
    contour = np.argwhere(border(mask))
    rng = np.random.default_rng(seed)
    for y, x in contour[rng.choice(len(contour), count, replace=False)]:
        normal = -np.array([gy[y, x], gx[y, x]]) / np.hypot(gy[y, x], gx[y, x])
        tip = np.round(np.array([y, x]) + length * normal).astype(int)
        cv2.line(out.view(np.uint8), (int(x), int(y)), (int(tip[1]), int(tip[0])), 1, 1)
    return out


@pytest.mark.parametrize("length, threshold", [(6, 15.0), (6, 25.0), (3, None)])
def test_spurs_go_and_limbs_stay(person, length, threshold):
    spurs = with_spurs(person, length)
    added = spurs & ~ndi.binary_dilation(person)  # more than a pixel off the boundary
    assert added.sum() >= (length - 2) * 25
    out = smooth_silhouette(spurs, threshold)
    assert (out & added).sum() <= 0.05 * added.sum()
    for p in limb_points(*person.shape):
        assert out[p], p
    assert iou(out, person) >= 0.93


def test_noise_is_reduced_at_the_automatic_threshold(person):
    raw = noisy(person, seed=5)
    r = skeleton_smoothing(raw)
    assert iou(r.smoothed, person) > iou(raw, person) + 0.01
    assert ndi.label(r.smoothed)[1] < ndi.label(raw)[1]
    for p in limb_points(*person.shape):
        assert r.smoothed[p], p


def test_holes_and_components():
    big_hole = disk((120, 200), (60, 60), 40) & ~disk((120, 200), (60, 60), 15)
    small_hole = disk((120, 200), (60, 150), 30) & ~disk((120, 200), (60, 150), 1.5)
    speck = np.zeros((120, 200), bool)
    speck[[5, 110], [100, 190]] = True
    mask = big_hole | small_hole | speck
    r = skeleton_smoothing(mask, 20.0)
    assert not r.smoothed[60, 60] and r.smoothed[60, 150]  # big hole kept, small one filled
    assert iou(r.smoothed[:, :105], big_hole[:, :105]) >= 0.95
    assert iou(r.smoothed[:, 105:], disk((120, 200), (60, 150), 30)[:, 105:]) >= 0.95
    assert not r.smoothed[5, 100] and not r.smoothed[110, 190]  # single pixels dropped
    assert ndi.label(r.smoothed)[1] == 2


def test_threshold_zero_returns_the_mask_within_a_pixel(person):
    raw = noisy(person, seed=2)
    r = skeleton_smoothing(raw, 0.0)
    assert not (r.smoothed & ~r.mask).any()
    assert not (r.mask & ~r.smoothed & ~border(r.mask)).any()


@given(st.integers(0, 2**31 - 1), st.floats(0.0, 40.0))
def test_smoothed_is_inside_the_kept_mask(seed, threshold):
    rng = np.random.default_rng(seed)
    raw = ndi.gaussian_filter(rng.random((40, 56)), 2.0) > 0.5
    r = skeleton_smoothing(raw, threshold)
    assert not (r.smoothed & ~r.mask).any()
    assert not (r.pruned & ~r.smoothed).any()
    assert not (r.mask & ~raw & ~ndi.binary_fill_holes(raw)).any()  # only holes get filled
    zero = skeleton_smoothing(raw, 0.0)
    edge = border(np.pad(raw, 1))[1:-1, 1:-1]  # outside the frame counts as background
    assert not (raw & ~zero.smoothed & ~edge).any()


def test_larger_thresholds_smooth_more(person):
    raw = noisy(person, seed=4)
    kept = [skeleton_smoothing(raw, t).pruned.sum() for t in (0.0, 10.0, 40.0, 160.0)]
    assert kept == sorted(kept, reverse=True) and kept[-1] < kept[0]


def test_the_same_anywhere_in_the_frame(person):
    raw = noisy(person, seed=3)[20:200, 90:230]   # cut: at the frame's edge, or beside background
    fields = ("mask", "distance", "importance", "skeleton", "pruned", "smoothed")
    results = []
    for top, left in ((0, 0), (37, 101), (120, 260)):
        frame = np.zeros((300, 400), bool)
        frame[top:top + 180, left:left + 140] = raw
        r = skeleton_smoothing(frame)
        np.testing.assert_array_equal(smooth_silhouette(frame), r.smoothed)
        assert r.mask.sum() == r.mask[top:top + 180, left:left + 140].sum()
        results.append([getattr(r, f)[top:top + 180, left:left + 140] for f in fields])
    for other in results[1:]:
        for a, b in zip(results[0], other):
            np.testing.assert_array_equal(a, b)


def test_empty_and_full_masks():
    r = skeleton_smoothing(np.zeros((20, 30), bool))
    assert not r.smoothed.any() and not r.skeleton.any() and (r.distance == 0).all()
    full = np.ones((48, 64), bool)
    r = skeleton_smoothing(full)
    assert r.smoothed.shape == full.shape and r.smoothed.dtype == np.bool_
    assert iou(r.smoothed, full) >= 0.98  # the frame is a rectangle with rounded corners
    assert not (full & ~skeleton_smoothing(full, 0.0).smoothed & ~border(np.pad(full, 1))[1:-1, 1:-1]).any()


def test_bad_input():
    with pytest.raises(ValueError, match="bool"):
        smooth_silhouette(np.zeros((5, 5), np.uint8))
    with pytest.raises(ValueError, match="2-D"):
        smooth_silhouette(np.zeros((5, 5, 3), bool))
    with pytest.raises(ValueError, match="threshold"):
        smooth_silhouette(np.zeros((5, 5), bool), -1.0)


def test_panel_has_five_tiles(person):
    r = skeleton_smoothing(noisy(person, seed=1))
    panel = smoothing_panel(r)
    assert panel.dtype == np.uint8 and panel.shape == (240, 5 * 320, 3)
    assert panel.reshape(240, 5, 320, 3).max(axis=(0, 2, 3)).min() > 0
