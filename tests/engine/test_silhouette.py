"""Silhouette extraction on synthetic scenes with a known, drawn truth."""

import cv2
import numpy as np
import pytest

from silpose.engine.silhouette import (SilhouetteExtractor, clean, extract_silhouette, foreground,
                                       median_background, select_subject)

H, W = 120, 160
SHIRT = (200, 40, 170)          # far from the background palette in chromaticity


def textured_background(rng):
    """A smooth random texture in muted greens and greys, float (H, W, 3)."""
    low = rng.uniform([60, 90, 60], [150, 190, 140], (H // 8, W // 8, 3)).astype(np.float32)
    return cv2.resize(low, (W, H), interpolation=cv2.INTER_LINEAR) + rng.normal(0, 6, (H, W, 3))


def person(cx, top, s=1.0):
    """A stick-and-blob person: head, torso, arms and legs; bool (H, W)."""
    m = np.zeros((H, W), np.uint8)
    p = lambda dx, dy: (int(cx + dx * s), int(top + dy * s))  # noqa: E731
    cv2.circle(m, p(0, 8), int(7 * s), 1, -1)
    cv2.rectangle(m, p(-9, 15), p(9, 50), 1, -1)
    for side in (-1, 1):
        cv2.line(m, p(5 * side, 48), p(10 * side, 85), 1, max(2, int(6 * s)))
        cv2.line(m, p(9 * side, 18), p(20 * side, 45), 1, max(2, int(4 * s)))
    return m.astype(bool)


def ellipse(center, axes):
    m = np.zeros((H, W), np.uint8)
    cv2.ellipse(m, center, axes, 0, 0, 360, 1, -1)
    return m.astype(bool)


def render(rng, background, people=(), shadows=(), darken=0.6):
    """Frame uint8: ``background`` darkened under ``shadows``, ``people`` painted, noise."""
    img = background.copy()
    for s in shadows:
        img[s] *= darken
    for p in people:
        img[p] = SHIRT
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.fixture
def scene(rng):
    bg = textured_background(rng)
    truth = person(80, 20)
    shadow = ellipse((102, 106), (28, 6)) & ~truth      # on the ground, touching the feet
    frame = render(rng, bg, [truth], [shadow])
    return frame, np.clip(bg, 0, 255).astype(np.uint8), truth, shadow


def test_silhouette_matches_the_drawn_person(scene):
    frame, background, truth, shadow = scene
    mask = extract_silhouette(frame, background)
    assert mask.dtype == bool and mask.shape == (H, W)
    assert iou(mask, truth) >= 0.95
    assert (mask & shadow).sum() <= 0.02 * shadow.sum()


def test_shadow_is_real_and_suppressed_only_with_shadow_on(scene):
    frame, background, truth, shadow = scene
    plain = foreground(frame, background, shadow=False)
    assert plain[shadow].mean() > 0.9                   # the shadow does change the image
    assert foreground(frame, background)[shadow].mean() < 0.02
    assert iou(extract_silhouette(frame, background, shadow=False), truth) < 0.8


def test_darker_than_shadow_min_is_foreground(rng):
    bg = textured_background(rng)
    patch = ellipse((80, 60), (30, 20))
    frame = render(rng, bg, shadows=[patch], darken=0.3)
    background = np.clip(bg, 0, 255).astype(np.uint8)
    assert foreground(frame, background, shadow_min=0.5)[patch].mean() > 0.95
    assert foreground(frame, background, shadow_min=0.2)[patch].mean() < 0.05


def whole_image_foreground(frame, background, threshold, shadow, shadow_min=0.5):
    """:func:`foreground`'s colour test on every pixel, as a reference."""
    i, b = frame.astype(np.float32), background.astype(np.float32)
    ii, bb, ib = (np.einsum("hwc,hwc->hw", u, v) for u, v in ((i, i), (b, b), (i, b)))
    changed = ii - 2 * ib + bb > threshold ** 2
    if shadow:
        alpha = ib / np.maximum(bb, 1.0)
        distortion = ii - alpha * ib
        changed &= ~((alpha >= shadow_min) & (alpha <= 1.0) & (distortion <= threshold ** 2))
    return changed


@pytest.mark.parametrize("threshold", [0.0, 5.5, 17.3, 30.0, 254.5, 255.0, 300.0, 442.0])
@pytest.mark.parametrize("shadow", [True, False])
def test_foreground_tests_every_pixel_that_can_have_changed(rng, threshold, shadow):
    background = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    frame = np.where(rng.random((H, W, 1)) < 0.5, rng.integers(0, 256, (H, W, 3)),
                     background * rng.uniform(0.3, 1.1, (H, W, 1)) + rng.normal(0, 10, (H, W, 3)))
    frame = np.clip(frame, 0, 255).astype(np.uint8)
    expected = whole_image_foreground(frame, background, threshold, shadow)
    np.testing.assert_array_equal(foreground(frame, background, threshold=threshold, shadow=shadow),
                                  expected)
    np.testing.assert_array_equal(foreground(frame[::-1, ::2], background[::-1, ::2],
                                             threshold=threshold, shadow=shadow), expected[::-1, ::2])


def specks(rng, density=0.3):
    """Random blobs and single pixels over the whole frame, touching its edges; bool (H, W)."""
    blobs = cv2.GaussianBlur(rng.random((H, W)), (0, 0), 2.0) > 0.52
    return blobs | (rng.random((H, W)) < density * 0.05)


@pytest.mark.parametrize("radius", [1, 2, 3])
def test_clean_on_the_box_is_clean_on_the_whole_image(rng, radius):
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    for mask in (specks(rng), specks(rng) & person(80, 20), np.ones((H, W), bool)):
        whole = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, kernel)
        whole = cv2.morphologyEx(whole, cv2.MORPH_CLOSE, kernel).view(bool)
        np.testing.assert_array_equal(clean(mask, radius), whole)
    assert not clean(np.zeros((H, W), bool), radius).any()


def test_select_subject_reports_the_whole_image_labels(rng):
    for k in range(6):
        mask = specks(rng)
        mask[:int(rng.integers(0, H // 2)), :int(rng.integers(0, W))] = False  # an odd-placed box
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.view(np.uint8),
                                                                       connectivity=8)
        chosen, info = select_subject(mask, min_area=1)
        best = int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) + 1
        assert info.label == best and info.candidates == n - 1
        assert info.bbox == tuple(int(v) for v in stats[best, :4])
        assert info.centroid == tuple(float(v) for v in centroids[best])
        np.testing.assert_array_equal(chosen, labels == best)


def test_roi_outside_the_image_selects_nothing(rng):
    mask = np.ones((H, W), bool)
    for roi in [(-30, 0, 20, 20), (0, -30, 20, 20), (W, 0, 20, 20), (0, H + 5, 20, 20)]:
        chosen, info = select_subject(mask, roi=roi)
        assert info is None and not chosen.any(), roi


def test_morphology_removes_specks_and_fills_pinholes():
    mask = np.zeros((H, W), bool)
    mask[30:90, 40:100] = True
    mask[60, 70] = False                                # pinhole
    mask[10, 10] = True                                 # speck
    out = clean(mask, 1)
    assert out[60, 70] and not out[10, 10]
    np.testing.assert_array_equal(clean(mask, 0), mask)


def test_median_background_from_frames_with_a_moving_person(rng):
    bg = textured_background(rng)
    frames = [render(rng, bg, [person(20 + 8 * k, 20)]) for k in range(15)]
    learned = median_background(frames, n=15)
    err = np.abs(learned.astype(float) - np.clip(bg, 0, 255))
    assert err.mean() < 2.0 and err.max() < 20
    assert np.abs(frames[0].astype(float) - np.clip(bg, 0, 255)).max() > 100  # the person is there
    ext = SilhouetteExtractor().learn(iter(frames), n=15)
    truth = person(60, 20)
    assert iou(ext(render(rng, bg, [truth])), truth) >= 0.95


def test_median_learn_takes_every_stride_th_frame_and_stops(rng):
    frames = iter([np.full((4, 4, 3), k, np.uint8) for k in range(100)])
    learned = median_background(frames, n=3, stride=10)   # frames 0, 10, 20
    assert learned[0, 0, 0] == 10
    assert next(frames)[0, 0, 0] == 21                    # did not read past frame 20


@pytest.mark.parametrize("method", ["mog2", "knn"])
def test_adaptive_subtractors_after_a_few_frames(rng, method):
    bg = textured_background(rng)
    # a slow learning rate once the empty scene is learned: MOG2's early rate,
    # 1 / (2 * frames seen), would absorb the torso where it overlaps itself
    ext = SilhouetteExtractor(method=method, history=50, learning_rate=0.002)
    ext.learn(render(rng, bg) for _ in range(10))
    for k in range(6):                                    # a person walks in
        truth = person(40 + 10 * k, 20)
        assert iou(ext(render(rng, bg, [truth])), truth) >= 0.95, k
        assert ext.last_info is not None


def test_mog2_maps_shadows_to_background(rng):
    bg = textured_background(rng)
    truth, shadow = person(80, 20), ellipse((102, 106), (28, 6)) & ~person(80, 20)
    ext = SilhouetteExtractor(method="mog2", history=50)
    ext.learn(render(rng, bg) for _ in range(10))
    mask = ext(render(rng, bg, [truth], [shadow]))
    assert (mask & shadow).sum() <= 0.05 * shadow.sum()
    ext = SilhouetteExtractor(method="mog2", history=50, shadow=False)
    ext.learn(render(rng, bg) for _ in range(10))
    assert (ext(render(rng, bg, [truth], [shadow])) & shadow).sum() > 0.5 * shadow.sum()


def test_roi_and_prior_select_the_right_one_of_two_people(rng):
    bg = textured_background(rng)
    big, small = person(45, 15, 1.1), person(125, 40, 0.7)
    frame, background = render(rng, bg, [big, small]), np.clip(bg, 0, 255).astype(np.uint8)
    mask = clean(foreground(frame, background))
    chosen, info = select_subject(mask)
    assert iou(chosen, big) > 0.9 and info.reason == "largest component"
    assert info.candidates == 2
    chosen, info = select_subject(mask, roi=(100, 30, 60, 90))
    assert iou(chosen, small) > 0.9 and "roi" in info.reason
    assert info.area < big.sum()
    chosen, info = select_subject(mask, prior=np.roll(small, 5, axis=1))
    assert iou(chosen, small) > 0.9 and "prior" in info.reason
    np.testing.assert_array_equal(extract_silhouette(frame, background, roi=(100, 30, 60, 90)),
                                  select_subject(mask, roi=(100, 30, 60, 90))[0])
    ext = SilhouetteExtractor(background, roi=(100, 30, 60, 90))
    assert iou(ext(frame), small) > 0.9
    assert iou(ext(frame, roi=(0, 0, 80, 120)), big) > 0.9


def test_reselect_chooses_again_from_the_same_frame(rng):
    bg = textured_background(rng)
    big, small = person(45, 15, 1.1), person(125, 40, 0.7)
    frame, background = render(rng, bg, [big, small]), np.clip(bg, 0, 255).astype(np.uint8)
    ext = SilhouetteExtractor(background)
    with pytest.raises(ValueError, match="no frame"):
        ext.reselect()
    nowhere = np.zeros((H, W), bool)
    nowhere[:4, :4] = True
    assert not ext(frame, prior=nowhere).any() and ext.last_info is None
    np.testing.assert_array_equal(ext.reselect(), extract_silhouette(frame, background))
    assert ext.last_info.reason == "largest component"
    assert iou(ext.reselect(roi=(100, 30, 60, 90)), small) > 0.9 and "roi" in ext.last_info.reason


def test_reselect_does_not_update_an_adaptive_background(rng):
    bg = textured_background(rng)
    once, twice = (SilhouetteExtractor(method="mog2", history=50) for _ in range(2))
    nowhere = np.zeros((H, W), bool)
    nowhere[:4, :4] = True
    for k in range(8):
        frame = render(rng, bg, [person(40 + 10 * k, 20)] if k > 3 else [])
        expected = once(frame)
        twice(frame, prior=nowhere)
        np.testing.assert_array_equal(twice.reselect(), expected)
        assert (twice.last_info is None) == (once.last_info is None)


def test_all_background_frame_gives_an_empty_mask_and_no_subject(rng):
    bg = textured_background(rng)
    background = np.clip(bg, 0, 255).astype(np.uint8)
    frame = render(rng, bg)
    assert not extract_silhouette(frame, background).any()
    ext = SilhouetteExtractor(background)
    assert not ext(frame).any() and ext.last_info is None
    chosen, info = select_subject(np.zeros((H, W), bool))
    assert info is None and not chosen.any()


def test_roi_away_from_everyone_selects_nothing(scene):
    frame, background, truth, _ = scene
    mask = clean(foreground(frame, background))
    chosen, info = select_subject(mask, roi=(0, 0, 20, 20))
    assert info is None and not chosen.any()


def test_select_all_keeps_every_component(rng):
    bg = textured_background(rng)
    two = [person(45, 15), person(125, 40, 0.7)]
    frame = render(rng, bg, two)
    mask = extract_silhouette(frame, np.clip(bg, 0, 255).astype(np.uint8), select="all")
    assert iou(mask, two[0] | two[1]) >= 0.95


@pytest.mark.parametrize("frame, background, match", [
    (np.zeros((10, 12, 3), np.uint8), np.zeros((10, 13, 3), np.uint8), r"\(10, 12, 3\).*\(10, 13, 3\)"),
    (np.zeros((10, 12), np.uint8), np.zeros((10, 12, 3), np.uint8), r"\(H, W, 3\).*\(10, 12\)"),
    (np.zeros((10, 12, 4), np.uint8), np.zeros((10, 12, 4), np.uint8), r"\(10, 12, 4\)"),
    (np.zeros((10, 12, 3), np.float32), np.zeros((10, 12, 3), np.uint8), "uint8"),
])
def test_bad_images(frame, background, match):
    with pytest.raises(ValueError, match=match):
        extract_silhouette(frame, background)


def test_bad_arguments(rng):
    img = np.zeros((H, W, 3), np.uint8)
    mask = np.zeros((H, W), bool)
    with pytest.raises(ValueError, match="roi"):
        select_subject(mask, roi=(0, 0, 0, 5))
    with pytest.raises(ValueError, match="not both"):
        select_subject(mask, roi=(0, 0, 5, 5), prior=mask)
    with pytest.raises(ValueError, match="prior"):
        select_subject(mask, prior=np.zeros((H, W + 1), bool))
    with pytest.raises(ValueError, match="bool"):
        select_subject(mask.astype(np.uint8))
    with pytest.raises(ValueError, match="select"):
        extract_silhouette(img, img, select="biggest")
    with pytest.raises(ValueError, match="method"):
        SilhouetteExtractor(method="mean")
    with pytest.raises(ValueError, match="median"):
        SilhouetteExtractor(img, method="mog2")
    with pytest.raises(ValueError, match="learn"):
        SilhouetteExtractor()(img)
    ext = SilhouetteExtractor(method="mog2")
    ext(img)
    with pytest.raises(ValueError, match=r"\(120, 161, 3\).*\(120, 160, 3\)"):
        ext(np.zeros((H, W + 1, 3), np.uint8))
    with pytest.raises(ValueError, match=r"\(120, 161, 3\)"):
        SilhouetteExtractor(img)(np.zeros((H, W + 1, 3), np.uint8))
