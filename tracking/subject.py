"""The subject's identity through a sequence: stay on the chosen person, say when lost.

Background subtraction finds every moving thing; the tracker must fit only its
person. :class:`SubjectTracker` picks that person's pixels from each frame's
foreground with three cues, and a small state machine says what it did:

- *where*: the predicted silhouette (the model rendered at the predicted pose)
  and the last mask moved by the last motion — a candidate blob must overlap
  them or have its centre near theirs;
- *what*: a colour histogram of the subject (:class:`~silpose.engine.appearance.Appearance`),
  updated only from frames where the subject was alone — a candidate whose
  colours are far from it is somebody else, and, once anyone else has been in
  view, so is one twice as far from it as the subject usually is;
- *how much*: a blob far larger than the prediction, or with many pixels off
  it or of colours the subject lacks, holds more than one person (a crossing,
  a group): only its pixels near the prediction and of the subject's colours
  (histogram back-projection) are kept.

States, logged by the tracker with every frame:

``tracking``  one blob, the subject alone;
``merged``    the subject's blob is joined with another's, or partly hidden by
              someone in front: the pixels the prediction and the colours
              explain are kept, the appearance is not updated;
``lost``      no blob passes the gates: nothing is fitted (never another
              person silently);
``reacquired`` after ``lost``, a blob with the subject's colours and size, within
              reach of where its last motion puts it, and cut by no edge of the image that
              the subject was not (a person coming in at an edge shows a part, whose
              colours say little of who it is).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from silpose.engine import crop
from silpose.engine.appearance import Appearance
from silpose.engine.silhouette import Subject

__all__ = ["SubjectConfig", "SubjectState", "SubjectTracker"]


@dataclass(frozen=True)
class SubjectConfig:
    """Gates of a :class:`SubjectTracker`."""

    min_area: int = 100              #: px; smaller blobs are nobody
    min_overlap: float = 0.2         #: of the prediction a blob must cover ...
    max_offset: float = 0.5          #: ... or its centre within this × its height of the predicted one
    max_colour: float = 0.55         #: Bhattacharyya distance above which a blob is someone else, ...
    colour_ratio: float = 2.0        #: ... as is a lone blob this × further than the subject's usual distance
    colour_margin: float = 0.25      #: ... and further than this, once others were seen:
    others_area: float = 0.3         #: blobs of this × the subject's area besides its own
    part_area: float = 0.3           #: such a blob's pixels of the subject's colours near it, if this × its
                                     #: area, are the subject partly hidden (kept, as in a merge)
    learn_ratio: float = 1.2         #: colours and size are learned from blobs up to this × the typical area
    reacquire_colour: float = 0.4    #: stricter, to take a blob back after a loss
    merge_ratio: float = 1.35        #: a blob this × one person's area at its height holds others too ...
    merge_foreign: float = 0.2       #: ... as does one with this fraction of colours the subject hardly
    colour_floor: float = 0.01       #: has (bins under this fraction of its histogram) ...
    merge_far: float = 0.4           #: ... or this fraction off the grown prediction
    merge_margin: float = 0.06       #: × height: the prediction grown by this keeps a merged blob's pixels
    area_range: tuple = (0.4, 2.5)   #: × the last area: sizes that can be the subject after a loss
    reacquire_reach: float = 0.5     #: × height: how far from where it should be it may be found, ...
    reacquire_speed: float = 0.25    #: ... plus this × height per frame lost
    piece_inside: float = 0.5        #: other blobs this much inside the grown prediction, ...
    piece_colour: float = 0.8        #: ... and this much of the subject's colours, are its own
    fragment_area: float = 0.3       #: pieces under this × the blob's area, ...
    fragment_margin: float = 0.15    #: ... within its box grown by this × its height, ...
    fragment_gap: float = 0.06       #: ... or this × its height from it, are its own


@dataclass(frozen=True)
class SubjectState:
    """What :meth:`SubjectTracker.choose` decided for one frame (logged in ``/fit``)."""

    state: str                       # tracking, merged, lost, reacquired
    candidates: int
    colour: float | None             # Bhattacharyya distance of the kept blob to the appearance
    overlap: float | None            # fraction of the prediction it covers
    bbox: tuple | None
    reason: str = ""                 # how the blob was chosen

    def subject(self, mask: np.ndarray) -> Subject | None:
        """The :class:`~silpose.engine.silhouette.Subject` record of the pixels kept, ``mask``
        (None when lost or empty)."""
        ys, xs = crop.pixels(mask)
        if not xs.size or self.bbox is None:
            return None
        overlap = int(round((self.overlap or 1.0) * xs.size))
        return Subject(0, int(xs.size), self.bbox, (float(xs.mean()), float(ys.mean())), overlap,
                       self.candidates, self.reason)

    def to_dict(self) -> dict:
        return {"state": self.state, "candidates": self.candidates, "colour": self.colour,
                "overlap": self.overlap, "bbox": None if self.bbox is None else list(self.bbox),
                "reason": self.reason}


class SubjectTracker:
    """Follows one person's blob through the frames' foregrounds.

    Examples
    --------
    >>> img = np.zeros((60, 60, 3), np.uint8)
    >>> img[10:50, 10:20], img[10:50, 40:50] = (0, 0, 200), (200, 0, 0)
    >>> fg = img.any(axis=2)
    >>> subject = SubjectTracker(SubjectConfig(min_area=50))
    >>> mask, st = subject.choose(fg, img, roi=(35, 5, 20, 50))       # the blue one, on the right
    >>> st.state, int(mask[:, 40:50].sum()), int(mask[:, 10:20].sum())
    ('tracking', 400, 0)
    """

    def __init__(self, config: SubjectConfig = SubjectConfig()):
        self.config = config
        self.appearance = Appearance()
        self.state = "new"
        self._last = None                 # (mask, centroid, height, area) when last seen alone or merged
        self._motion = np.zeros(2)
        self._lost_frames = 0             # frames since the loss
        self._sizes = deque(maxlen=10)    # (height, area) of the last frames alone
        self._cut = deque(maxlen=10)      # the image's edges its blob touched in those frames
        self._distances = deque(maxlen=10)  # colour distances of the last blobs kept alone
        self._others = False              # whether anyone else was ever in view (someone to switch to)

    def choose(self, foreground: np.ndarray, image: np.ndarray, prior: np.ndarray | None = None,
               roi=None) -> tuple[np.ndarray, SubjectState]:
        """The subject's pixels among ``foreground``'s blobs, and the state.

        ``roi`` ``(x, y, w, h)`` picks the subject on the first frame (else the
        largest blob); ``prior`` is the predicted silhouette, joined with the
        last mask moved by the last motion.
        """
        cfg = self.config
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(
            np.ascontiguousarray(foreground, dtype=np.uint8), connectivity=8)
        ids = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= cfg.min_area]
        empty = np.zeros(foreground.shape, bool)
        if self.state == "new" or self._last is None:
            return self._first(labels, stats, ids, image, roi, empty)
        expected = self._expected(prior)
        self._others |= np.count_nonzero(stats[ids, cv2.CC_STAT_AREA] >= cfg.others_area * self._area()) > 1
        if self.state == "lost":
            return self._reacquire(labels, stats, centroids, ids, image, empty)
        predicted, expected_area = self._predicted_centroid(expected), max(int(expected.sum()), 1)
        covered = np.bincount(labels[expected], minlength=n)     # each blob's pixels on the expectation
        near_blobs = []                                          # (overlap, -offset, k)
        for k in ids:
            overlap = float(covered[k]) / expected_area
            offset = np.linalg.norm(centroids[k] - predicted) / self._height()
            if overlap >= cfg.min_overlap or offset <= cfg.max_offset:
                near_blobs.append((overlap, -offset, k))
        if not near_blobs:
            return self._lose(len(ids), empty)
        if self.state == "merged" and len(near_blobs) > 1:
            near_blobs = self._out_of_merge(near_blobs, labels, stats, image)
        overlap, _, k = max(near_blobs, key=lambda b: b[:2])
        blob = labels == k
        grow = max(1, int(round(cfg.merge_margin * self._height())))
        alone = self._alone(stats, [k])
        near = _grown(expected, grow)
        # the pieces of a person split by something in front (a pole) or by a collar the
        # background shares (the head): mostly inside the grown prediction of the model (the last
        # mask may hold someone else), of the subject's colours, and together no bigger than the
        # person is at their joint height
        pieces = self._pieces(labels, stats, k, near if prior is None else _grown(prior, grow), image)
        if pieces.any():
            joined = self._alone(stats, [k, *np.flatnonzero(pieces)])
            together = stats[pieces, cv2.CC_STAT_AREA].sum() + stats[k, cv2.CC_STAT_AREA]
            if together <= cfg.merge_ratio * joined:
                blob, alone = blob | pieces[labels], joined
        area = int(blob.sum())
        mine = self.appearance.likely(image, blob, cfg.colour_floor)
        foreign = area - int(mine.sum())                 # of colours the subject hardly has
        far = area - int((blob & near).sum())            # off the prediction (fast motion, or someone)
        merged = (area > cfg.merge_ratio * alone
                  or foreign > cfg.merge_foreign * area or far > cfg.merge_far * area)
        if merged:
            blob = blob & near & mine
        else:
            blob = self._with_fragments(blob, labels, stats, k, near, image)
        colour, limit, behind = self.appearance.distance(image, blob), self._colour_limit(cfg.max_colour), False
        if not merged and colour > limit:
            # unlike the subject as a whole: someone in front of it, or in its place. Its own pixels
            # (near the prediction, of its colours), where enough remain, are kept as in a merge
            part = blob & near & mine
            if part.sum() >= cfg.part_area * alone:
                blob, colour, behind = part, self.appearance.distance(image, part), True
        # the part left of someone in front need only be as like the subject as a blob taken back
        # after a loss: some of the other's pixels share the subject's colours and stay in it
        if colour > (cfg.max_colour if merged else cfg.reacquire_colour if behind else limit):
            return self._lose(len(ids), empty, colour)
        if not (merged or behind):
            self._distances.append(colour)
        merged |= behind
        self.state = "merged" if merged else "tracking"
        # the colours and sizes learn only from frames where the subject is surely alone, the
        # colours only from the pixels the prediction covers (not another person's touching it)
        self._seen(blob, image, update=not merged and area <= cfg.learn_ratio * alone,
                   colours=None if prior is None else blob & np.asarray(prior, bool))
        reason = ("largest overlap with prior" if prior is not None
                  else "largest overlap with the last mask moved")
        if merged:
            reason += "; merged with others: only its pixels near the prediction and of the subject's colours"
        return blob, SubjectState(self.state, len(ids), colour, overlap, _bbox(blob), reason)

    # ------------------------------------------------------------------ states
    def _first(self, labels, stats, ids, image, roi, empty):
        if not ids:
            return empty, SubjectState("lost", 0, None, None, None)
        if roi is not None:
            x, y, w, h = (int(v) for v in roi)
            inside = labels[max(y, 0):y + h, max(x, 0):x + w]
            score = {k: int((inside == k).sum()) for k in ids}
            reason = f"largest overlap with roi {(x, y, w, h)}"
        else:
            score = {k: int(stats[k, cv2.CC_STAT_AREA]) for k in ids}
            reason = "largest component"
        k = max(ids, key=lambda k: (score[k], stats[k, cv2.CC_STAT_AREA]))
        if score[k] == 0:
            return empty, SubjectState("lost", len(ids), None, None, None)
        blob = self._with_fragments(labels == k, labels, stats, k)
        self.state = "tracking"
        self._seen(blob, image, update=True)
        return blob, SubjectState("tracking", len(ids), 0.0, None, _bbox(blob), reason)

    def _reacquire(self, labels, stats, centroids, ids, image, empty):
        cfg = self.config
        self._lost_frames += 1
        lo, hi = (r * self._area() for r in cfg.area_range)
        # people do not jump: the subject is within reach of where its last motion puts it
        guess = self._last[1] + self._motion * self._lost_frames
        reach = self._height() * (cfg.reacquire_reach + cfg.reacquire_speed * self._lost_frames)
        # the edges the subject is cut by as a rule (a close shot's feet), not just as it left
        cut = {e for e in _EDGES if sum(e in c for c in self._cut) >= 0.8 * len(self._cut)}
        scored = []
        for k in ids:
            if not lo <= stats[k, cv2.CC_STAT_AREA] <= hi or np.linalg.norm(centroids[k] - guess) > reach \
                    or _edges(stats[k, :4], labels.shape) - cut:
                continue
            blob = labels == k
            scored.append((self.appearance.distance(image, blob), k, blob))
        if not scored or min(scored, key=lambda s: s[0])[0] > self._colour_limit(cfg.reacquire_colour):
            return empty, SubjectState("lost", len(ids), None, None, None)
        colour, k, blob = min(scored, key=lambda s: s[0])
        self._motion = np.zeros(2)
        self._lost_frames = 0
        self.state = "reacquired"
        self._seen(blob, image, update=False)
        self.state = "tracking"
        return blob, SubjectState("reacquired", len(ids), colour, None, _bbox(blob),
                                  "the subject's colours and size, near where it was lost")

    def _lose(self, candidates, empty, colour=None):
        self.state, self._lost_frames = "lost", 0
        return empty, SubjectState("lost", candidates, colour, None, None)

    # ------------------------------------------------------------------ pieces
    def _out_of_merge(self, near_blobs, labels, stats, image) -> list:
        """Of the blobs near where the subject should be as a merge splits, those of one person's size
        (:meth:`_alone`) and the subject's colours, if any: the prediction, fitted to the merged pixels,
        is a poor guide then (vtest from frame 480: at the split the subject's blob and one of two
        others covered the prediction alike, 0.36 each, and the nearer centre was the others')."""
        cfg = self.config
        single = [b for b in near_blobs
                  if stats[b[2], cv2.CC_STAT_AREA] <= cfg.merge_ratio * self._alone(stats, [b[2]])
                  and self.appearance.distance(image, labels == b[2]) <= self._colour_limit(cfg.max_colour)]
        return single or near_blobs

    def _pieces(self, labels, stats, k, region, image) -> np.ndarray:
        """Which components (bool per label) other than ``k`` lie ``piece_inside`` in ``region``
        with ``piece_colour`` of their pixels of the subject's colours."""
        cfg = self.config
        share = np.bincount(labels[region], minlength=len(stats)) / stats[:, cv2.CC_STAT_AREA]
        out = share >= cfg.piece_inside
        out[[0, k]] = False
        out[np.flatnonzero(out)] = self._of_colour(labels, stats, np.flatnonzero(out), image)
        return out

    def _of_colour(self, labels, stats, ids, image) -> np.ndarray:
        """Whether each component of ``ids`` has ``piece_colour`` of its pixels of the subject's colours
        (each looked at on its own box, from ``stats``)."""
        cfg = self.config
        out = np.zeros(len(ids), bool)
        for n, i in enumerate(ids):
            x, y, w, h = (int(v) for v in stats[i, :4])
            piece = labels[y:y + h, x:x + w] == i
            out[n] = (self.appearance.likely(image[y:y + h, x:x + w], piece, cfg.colour_floor).sum()
                      >= cfg.piece_colour * piece.sum())
        return out

    def _with_fragments(self, blob, labels, stats, k, near=None, image=None):
        """``blob`` with the small pieces of the same person split off it (a thin shin opened
        away, a pole in front, a head above a collar the background shares): components under
        ``fragment_area`` × its area whose boxes lie in its box grown by ``fragment_margin`` ×
        its height or that come within ``fragment_gap`` × its height of it, and, once the subject
        is known, that touch ``near`` and are of the subject's colours (a piece of another person
        passing behind is not; learned once, it would teach the subject their colours)."""
        cfg = self.config
        x, y, w, h = (int(v) for v in stats[k, :4])
        m = cfg.fragment_margin * h
        small = stats[:, cv2.CC_STAT_AREA] < cfg.fragment_area * stats[k, cv2.CC_STAT_AREA]
        inside = ((stats[:, 0] >= x - m) & (stats[:, 0] + stats[:, 2] <= x + w + m)
                  & (stats[:, 1] >= y - m) & (stats[:, 1] + stats[:, 3] <= y + h + m))
        pieces = np.flatnonzero(small & (inside | _within(blob, labels, stats, k, cfg.fragment_gap * h)))
        pieces = pieces[pieces != 0]
        if near is not None and pieces.size:
            pieces = np.intersect1d(pieces, np.unique(labels[near]))
            pieces = pieces[self._of_colour(labels, stats, pieces, image)]
        return blob | np.isin(labels, pieces) if pieces.size else blob

    def _seen(self, blob, image, *, update: bool, colours=None):
        ys, xs = crop.pixels(blob)
        centroid = np.array([xs.mean(), ys.mean()])
        if self._last is not None and self.state != "reacquired":
            self._motion = centroid - self._last[1]
        self._last = (blob, centroid, float(ys.max() - ys.min() + 1), int(blob.sum()))
        if update:
            self.appearance.update(image, blob if colours is None or not colours.any() else colours)
            self._sizes.append(self._last[2:])
            self._cut.append(_edges((xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1),
                                    blob.shape))

    def _colour_limit(self, limit: float) -> float:
        """``limit``, or ``colour_ratio`` × the subject's usual colour distance when that is lower and
        someone else has been in view: a person walking behind another is replaced, blob for blob, by
        someone whose colours are twice as far from the subject's as the subject's own usually are
        (vtest: 0.38–0.45 against 0.12–0.23), though under ``max_colour``. Never under
        ``colour_margin``. Alone in view, the subject has nobody to be mistaken for, and its
        colours may drift far as it turns (a rendered body's kick: parts of other colours)."""
        if not self._others or len(self._distances) < 5:
            return limit
        usual = self.config.colour_ratio * float(np.median(self._distances))
        return min(limit, max(self.config.colour_margin, usual))

    def _alone(self, stats, ids) -> float:
        """The area one person would have at the height of components ``ids`` together (nearer the
        camera, taller and bigger); the height of the main piece alone would leave out a head split
        off it, and a blob with its head would look like two people. The height counts up to 1.1 ×
        (and down to 0.9 ×) the usual one: a person's grows slowly, while two alike people, one
        nearer and lower in the image, make a blob 1.2–1.3 × as tall that would pass for one person
        (vtest from frame 600, where a range of 0.7–1.4 let the pair teach the subject their size)."""
        top = stats[ids, cv2.CC_STAT_TOP].min()
        height = (stats[ids, cv2.CC_STAT_TOP] + stats[ids, cv2.CC_STAT_HEIGHT]).max() - top
        return self._area() * float(np.clip(height / self._height(), 0.9, 1.1)) ** 2

    def _height(self) -> float:
        """The subject's typical height in pixels (median of its last frames alone)."""
        return float(np.median([h for h, _ in self._sizes])) if self._sizes else self._last[2]

    def _area(self) -> float:
        """The subject's typical area in pixels (median of its last frames alone)."""
        return float(np.median([a for _, a in self._sizes])) if self._sizes else self._last[3]

    def _expected(self, prior):
        """Where the subject should be: the last mask moved by the last motion, with the prior
        (so that a poor fit's prediction alone cannot lose the person)."""
        dx, dy = (int(round(v)) for v in self._motion)
        moved = np.roll(self._last[0], (dy, dx), axis=(0, 1))
        if prior is not None and prior.any():
            return moved | np.asarray(prior, bool)
        return moved

    def _predicted_centroid(self, expected):
        ys, xs = crop.pixels(expected)
        return np.array([xs.mean(), ys.mean()]) if xs.size else self._last[1] + self._motion


def _within(blob: np.ndarray, labels: np.ndarray, stats: np.ndarray, k: int, gap: float) -> np.ndarray:
    """Which components (bool per label) come within ``gap`` pixels of ``blob`` (component ``k``):
    those with a pixel in the blob grown by ``gap``."""
    grown = _grown(blob, max(1, int(round(gap))))
    out = np.zeros(len(stats), bool)
    out[np.unique(labels[grown])] = True
    out[[0, k]] = False
    return out


def _edges(box, shape: tuple) -> set:
    """The image's edges (``"left"``, ``"top"``, ``"right"``, ``"bottom"``) that a box
    ``(x, y, w, h)`` touches.

    A lost subject is taken back only from a blob cut by no edge that its own blob was not cut by
    in 8 of its last 10 frames alone: a person walking out of view leaves at an edge and someone
    else may come in there, and the part that shows has few of their colours (vtest from frame
    180: the subject left on the right, and 8 frames later a man in a black coat, cut by the edge,
    was taken back for the man in a black jacket). A person cut by the same edge all along (a
    close shot, the feet out of view) can still be taken back.

    Examples
    --------
    >>> sorted(_edges((0, 5, 4, 15), (20, 20))), _edges((3, 5, 4, 10), (20, 20))
    (['bottom', 'left'], set())
    """
    x, y, w, h = (int(v) for v in box)
    return {edge for edge, touches in zip(_EDGES, (x <= 0, y <= 0, x + w >= shape[1], y + h >= shape[0]))
            if touches}


_EDGES = ("left", "top", "right", "bottom")


def _grown(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` dilated by a square of ``radius`` pixels."""
    kernel = np.ones((2 * radius + 1,) * 2, np.uint8)
    return cv2.dilate(np.ascontiguousarray(mask, dtype=bool).view(np.uint8), kernel).view(bool)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    return (int(x), int(y), int(w), int(h)) if w else None
