"""The subject's identity: two walkers crossing, the tracked one kept (checked against the truth)."""

import cv2
import numpy as np

from silpose.data import another_body
from silpose.engine import Camera, draw_model, render_silhouette
from silpose.engine.appearance import Appearance, bhattacharyya, colour_histogram
from silpose.tracking.subject import SubjectConfig, SubjectTracker

CAMERA = Camera.look_at((0, 1.5, 6.0), (0, 0.9, 0), width=240, height=160, fov_y_deg=50)


def _walker(model, rest, x0, direction, z, k):
    phi = 0.5 * k
    x = model.pose(rest, root_tx=x0 + direction * 0.12 * k, root_tz=z, root_ry=direction * np.pi / 2,
                   l_hip_x=0.35 * np.sin(phi), r_hip_x=-0.35 * np.sin(phi))
    x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()
    return x


def _grey(image):
    """The other person wears grey: same shading, no hue."""
    return cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)


def test_two_walkers_crossing_keep_the_tracked_one():
    model, rest = another_body(1, rings=8, segments=12)
    background = np.full((160, 240, 3), (120, 60, 140), np.uint8)
    follow = SubjectTracker(SubjectConfig(min_area=50))
    states, kept_b = [], []
    for k in range(24):
        a = _walker(model, rest, -1.4, +1, 0.0, k)           # the subject, nearer, walking right
        b = _walker(model, rest, 1.4, -1, -1.0, k)           # another person, behind, walking left
        image = _grey(draw_model(model, b, CAMERA, background=background))          # other clothes
        mask_a, mask_b = (render_silhouette(model, x, CAMERA) for x in (a, b))
        image[mask_a] = draw_model(model, a, CAMERA, background=background)[mask_a]
        foreground = mask_a | mask_b
        prior = None
        if k >= 2:   # the tracker's prediction: damped constant velocity from the last two poses
            last, before = (_walker(model, rest, -1.4, +1, 0.0, k - d) for d in (1, 2))
            prior = render_silhouette(model, last + 0.5 * (last - before), CAMERA)
        roi = None
        if k == 0:
            ys, xs = np.nonzero(mask_a)
            roi = (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        kept, state = follow.choose(foreground, image, prior, roi)
        states.append(state.state)
        visible_b = mask_b & ~mask_a
        kept_b.append((kept & visible_b).sum() / max(kept.sum(), 1))
        assert kept.any() and (kept & mask_a).sum() / mask_a.sum() > 0.6     # on the subject every frame
    assert "merged" in states                                                # they did cross
    assert max(kept_b) < 0.2                                                 # never the other person


def test_lost_when_only_someone_else_is_there():
    img = np.zeros((60, 60, 3), np.uint8)
    img[10:50, 10:20] = (0, 0, 200)
    img[10:50, 40:50] = (200, 0, 0)
    follow = SubjectTracker(SubjectConfig(min_area=50))
    follow.choose(img.any(axis=2), img, roi=(5, 5, 20, 50))              # the red one
    other = np.zeros_like(img)
    other[10:50, 12:22] = (200, 0, 0)                                     # a blue one where red was
    mask, state = follow.choose(other.any(axis=2), other)
    assert state.state == "lost" and not mask.any()
    back = np.zeros_like(img)
    back[10:50, 30:40] = (0, 0, 200)                                      # red again, elsewhere
    mask, state = follow.choose(back.any(axis=2), back)
    assert state.state == "reacquired" and mask[:, 30:40].all(axis=1)[10:50].all()


def test_appearance_distance_orders_colours():
    img = np.zeros((10, 30, 3), np.uint8)
    img[:, :10], img[:, 10:20], img[:, 20:] = (0, 0, 200), (0, 30, 200), (200, 0, 0)
    parts = [np.zeros((10, 30), bool) for _ in range(3)]
    for i, p in enumerate(parts):
        p[:, 10 * i:10 * i + 10] = True
    model = Appearance()
    model.update(img, parts[0])
    assert model.distance(img, parts[0]) == 0.0
    assert model.distance(img, parts[1]) < model.distance(img, parts[2]) == 1.0
    h = colour_histogram(img, parts[2])
    assert np.isclose(bhattacharyya(h, h), 0.0) and np.isclose(h.sum(), 1.0)


def _striped(x0, red_rows, other_rows=0, bystander=False, green=False):
    """A 12 × 60 px person: green, red on top, and optionally a bluish bottom of someone else's in
    front; with ``green``, all green (someone else, with only the subject's lower colour); with
    ``bystander``, a grey person far to the right."""
    img = np.zeros((80, 100, 3), np.uint8)
    img[10:70, x0:x0 + 12] = (0, 180, 0)
    if not green:
        img[10:10 + red_rows, x0:x0 + 12] = (0, 0, 200)
    if other_rows:
        img[70 - other_rows:70, x0:x0 + 12] = (200, 120, 0)
    if bystander:
        img[12:70, 80:92] = (150, 150, 150)
    return img


def _follow(config, bystander, **then):
    """The subject's colours vary over 7 frames, then the blob in its place is ``_striped(28, 30, **then)``."""
    tracker = SubjectTracker(config)
    first = _striped(20, 30, bystander=bystander)
    tracker.choose(first.any(axis=2), first, roi=(15, 5, 25, 70))
    for k, rows in enumerate([26, 34, 28, 32, 27, 33, 30]):
        img = _striped(21 + k, rows, bystander=bystander)
        assert tracker.choose(img.any(axis=2), img)[1].state == "tracking"
    other = _striped(28, 30, bystander=bystander, **then)
    return tracker, *tracker.choose(other.any(axis=2), other)


def test_with_others_in_view_a_blob_far_less_like_the_subject_than_usual_is_someone_else():
    """vtest: walking behind a man in black, the chosen person's blob becomes his. Here the stand-in
    has only the subject's lower colour (colour distance 0.54: under the absolute 0.55, far from the
    subject's own 0.02-0.05). Lost, not followed; then reacquired."""
    tracker, _, state = _follow(SubjectConfig(min_area=50), bystander=True, green=True)
    assert state.state == "lost" and 0.25 < state.colour < 0.55
    back = _striped(29, 30, bystander=True)
    mask, state = tracker.choose(back.any(axis=2), back)
    assert state.state == "reacquired" and mask[10:70, 29:41].all() and not mask[:, 80:].any()
    # the absolute limit alone keeps the stand-in: what this checks is the relative one
    assert _follow(SubjectConfig(min_area=50, colour_ratio=100.0), bystander=True, green=True)[2].state == "tracking"


def test_someone_in_front_of_the_subject_leaves_its_own_pixels():
    """vtest: a man in black walks in front of the chosen person. The blob is a sixth someone else's
    colours (distance 0.30, over the relative limit): the subject's own pixels are kept, as in a merge."""
    _, mask, state = _follow(SubjectConfig(min_area=50), bystander=True, other_rows=10)
    assert state.state == "merged" and state.colour < 0.1
    assert mask[10:60, 28:40].all() and not mask[60:70].any()       # not the bluish bottom in front


def _behind(front_rows, config=SubjectConfig(min_area=50)):
    """The striped subject with a 2-row blue bag, then someone in that blue in front of its bottom
    ``front_rows`` rows: the pixels of the subject's colours near it include the other's blue."""
    def image(x0, red_rows, rows):
        img = _striped(x0, red_rows, bystander=True)
        img[70 - max(rows, 2):70, x0:x0 + 12] = (200, 120, 0)
        return img
    tracker = SubjectTracker(config)
    first = image(20, 30, 0)
    tracker.choose(first.any(axis=2), first, roi=(15, 5, 25, 70))
    for k, rows in enumerate([26, 34, 28, 32, 27, 33, 30]):
        img = image(21 + k, rows, 0)
        assert tracker.choose(img.any(axis=2), img)[1].state == "tracking"
    other = image(28, 30, front_rows)
    return tracker.choose(other.any(axis=2), other)[1]


def test_a_subject_partly_behind_someone_sharing_a_colour_is_kept():
    """vtest, frame 149: the chosen person behind the man in black, whose dark clothes share the
    person's jeans' colours. Its pixels of its own colours (0.34 from it: over the relative limit of
    0.25, under the 0.4 of a blob taken back after a loss) are kept, as in a merge; with 25 of its 60
    rows covered (0.43) it is lost; and held to the relative limit it was lost too."""
    state = _behind(20)
    assert state.state == "merged" and 0.25 < state.colour < 0.4
    assert _behind(25).state == "lost"
    assert _behind(20, SubjectConfig(min_area=50, reacquire_colour=0.25)).state == "lost"


def test_alone_in_view_the_subject_is_kept_when_its_colours_drift():
    """Nobody else was ever in view: the same change of colours is the subject turning, not a switch
    (a lone mocap subject's kick showed parts of other colours and was lost under the relative limit)."""
    assert _follow(SubjectConfig(min_area=50), bystander=False, other_rows=10)[2].state == "tracking"
    assert _follow(SubjectConfig(min_area=50), bystander=False, green=True)[2].state == "tracking"


def test_a_head_split_off_by_a_collar_is_the_subjects():
    """Mocap: the neck's colour matches the wall behind it, and the head is a blob of its own 5 %
    of the height above the torso, outside the torso's box grown by 15 %. Dropped, it cost a
    four-view track 150 mm (the silhouettes had no head, the model did); it is the subject's."""
    img = np.zeros((80, 100, 3), np.uint8)
    img[21:70, 40:52] = (0, 160, 0)                  # torso and legs, 49 px
    img[7:19, 42:50] = (120, 160, 220)               # the head, 3 px above
    roi = (35, 20, 25, 55)
    follow = SubjectTracker(SubjectConfig(min_area=20))
    mask, state = follow.choose(img.any(axis=2), img, roi=roi)
    assert state.state == "tracking" and mask[7:19, 42:50].all() and mask[21:70, 40:52].all()
    # and so it stays, alone: one person's area is taken at the height of the torso and the head
    # together (at the torso's, 0.6 of it, the blob looked like 1.4 people, a merge)
    mask, state = follow.choose(img.any(axis=2), img, prior=mask)
    assert state.state == "tracking" and mask[7:19, 42:50].all()
    # within a pixel only, the gap is too wide: what this checks is the gap rule
    narrow = SubjectTracker(SubjectConfig(min_area=20, fragment_gap=0.02))
    assert not narrow.choose(img.any(axis=2), img, roi=roi)[0][7:19].any()


def _tracked(image, x0, roi):
    """A tracker that took ``image(x0)``'s subject in ``roi`` and followed it alone for 6 frames, a pixel
    to the right each."""
    tracker = SubjectTracker(SubjectConfig(min_area=50))
    first = image(x0)
    tracker.choose(first.any(axis=2), first, roi=roi)
    for k in range(1, 7):
        img = image(x0 + k)
        assert tracker.choose(img.any(axis=2), img)[1].state == "tracking"
    return tracker


def test_two_alike_people_one_nearer_and_overlapping_are_a_merge():
    """vtest, frame 600 on: two men in dark clothes walk side by side, the nearer one lower in the
    image. Their blob is 1.24 × one man's height; taken for one man nearer the camera (the area one
    person has at that height), it passed for him alone, the subject's size was learned from it, and
    when they split both were kept. A person's height grows slowly, so one frame's blob counts at most
    1.1 × the usual height: this blob is a merge."""
    def image(x0, other=False):
        img = np.zeros((100, 120, 3), np.uint8)
        img[20:70, x0:x0 + 12] = (60, 60, 70)
        if other:
            img[32:82, x0 + 8:x0 + 20] = (60, 60, 70)
        return img
    tracker = _tracked(image, 30, roi=(25, 15, 22, 60))
    both = image(37, other=True)
    assert tracker.choose(both.any(axis=2), both)[1].state == "merged"


def _lost_then(rows, *frames):
    """A red subject at ``rows`` (x 40-50), lost for a frame, then the states of ``frames``
    (column ranges of the same colours at the same rows)."""
    img = np.zeros((60, 60, 3), np.uint8)
    img[rows, 40:50] = (0, 0, 200)
    follow = SubjectTracker(SubjectConfig(min_area=50))
    follow.choose(img.any(axis=2), img, roi=(35, 0, 20, 60))
    gone = np.zeros_like(img)
    assert follow.choose(gone.any(axis=2), gone)[1].state == "lost"
    states = []
    for x0, x1 in frames:
        frame = np.zeros_like(img)
        frame[rows, x0:x1] = (0, 0, 200)
        mask, state = follow.choose(frame.any(axis=2), frame)
        states.append(state.state)
        assert mask.any() == (state.state == "reacquired")
    return states


def test_a_blob_cut_by_the_image_edge_is_not_taken_back_until_wholly_in_view():
    """A lost subject is reacquired from a blob of its colours only once the blob is clear of the
    image's edges: a part of someone coming in there says little of who they are."""
    assert _lost_then(slice(10, 50), (52, 60), (46, 56)) == ["lost", "reacquired"]


def test_a_subject_always_cut_by_an_edge_is_still_taken_back():
    """Feet out of view all along (the bottom edge): a blob cut there is no reason to doubt it."""
    assert _lost_then(slice(20, 60), (46, 56)) == ["reacquired"]
    assert _lost_then(slice(20, 60), (52, 60)) == ["lost"]         # the right edge, which it was not cut by


def test_out_of_a_merge_the_blob_of_one_person_with_its_colours_is_the_subject():
    """vtest from frame 480: the subject walks into two others and out again. Fitted to the merged
    pixels, the prediction lies more on the pair than on the subject as they split; the pair's blob,
    two people's size, is not the subject."""
    def image(x0, pair_x0=None):
        img = np.concatenate([_striped(x0, 30), np.zeros((80, 40, 3), np.uint8)], axis=1)   # 140 px wide
        if pair_x0 is not None:
            img[10:70, pair_x0:pair_x0 + 24] = (200, 120, 0)                   # two people side by side
        return img
    tracker = _tracked(image, 20, roi=(15, 5, 25, 70))
    merged = image(27, pair_x0=39)
    assert tracker.choose(merged.any(axis=2), merged)[1].state == "merged"
    split = image(28, pair_x0=42)
    prior = np.zeros(split.shape[:2], bool)
    prior[10:70, 36:60] = True                                                  # drawn onto the pair
    mask, state = tracker.choose(split.any(axis=2), split, prior)
    assert mask[10:70, 28:40].all() and not mask[:, 42:].any(), state
