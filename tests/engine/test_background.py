"""The background model: learned over a source, slowly updated outside the foreground, described."""

import numpy as np
import pytest

from silpose.engine.silhouette import SilhouetteExtractor


def _frame(level, person_at=None):
    image = np.full((40, 60, 3), level, np.uint8)
    if person_at is not None:
        image[10:35, person_at:person_at + 8] = (20, 200, 40)
    return image


def test_slow_update_follows_the_light_and_never_learns_the_subject():
    extractor = SilhouetteExtractor(_frame(100), update_rate=0.05, update_margin=2, min_area=20)
    expected = 100.0
    for k in range(60):                                 # the light rises by 30 while the subject stands
        extractor(_frame(100 + k // 2, person_at=25))
        expected += 0.05 * (100 + k // 2 - expected)    # B <- (1 - r) B + r I, by hand
    bg = extractor.background.astype(int)
    assert abs(bg[5, 5, 0] - expected) <= 0.5 and bg[5, 5, 0] > 115
    assert np.all(bg[10:35, 25:33] == 100)              # the subject's pixels were never blended in
    mask = extractor(_frame(125, person_at=25))
    grown = np.zeros_like(mask)
    grown[8:37, 23:35] = True                           # the subject and the margin kept out of the update
    assert mask[10:35, 25:33].all() and not (mask & ~grown).any()   # the brighter floor is background


def test_fixed_background_flags_the_light_change():
    extractor = SilhouetteExtractor(_frame(100), min_area=20)
    assert extractor(_frame(140)).any()                # no update: a change of light reads as foreground


def test_describe_says_what_was_used():
    learned = SilhouetteExtractor(update_rate=0.01).learn([_frame(100)] * 5, 5, 1)
    text = learned.describe()
    assert "temporal median of 5 frames" in text and "rate 0.01" in text and "shadows" in text
    assert "no shadow test" in SilhouetteExtractor(_frame(1), shadow=False).describe()
    with pytest.raises(ValueError, match="update_rate"):
        SilhouetteExtractor(_frame(1), update_rate=2.0)
