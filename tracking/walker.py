"""The walker before a run: the whole video a window is cut from, and a camera from the walker.

A run over a few frames of a long video still learns its background from the
whole video (:func:`whole_source`: a slow walker leaves a ghost in a median of
the frames tracked only), and, given no camera, calibrates one from the chosen
person walking over the frames from the first one tracked
(:func:`self_calibrate`: the subject followed by
:class:`~silpose.tracking.subject.SubjectTracker`, its head and foot points
given to :func:`~silpose.engine.selfcalib.calibrate_from_walker`).
"""

from __future__ import annotations

import numpy as np

from silpose.engine import BodyModel
from silpose.engine.selfcalib import SelfCalibration, calibrate_from_walker, head_foot
from silpose.engine.silhouette import SilhouetteExtractor

from .sources import FolderSource, VideoSource
from .subject import SubjectConfig, SubjectTracker

__all__ = ["SELF_CALIBRATION_FRAMES", "self_calibrate", "whole_source"]

#: Frames whose walker calibrates a camera when none is given.
SELF_CALIBRATION_FRAMES = 30


def whole_source(source):
    """The whole video or folder a (single-view) source reads part of; else the source itself."""
    if type(source) in (VideoSource, FolderSource):
        return type(source)(source.path)
    return source


def self_calibrate(source, extractor: SilhouetteExtractor, roi, model: BodyModel,
                   frames: int = SELF_CALIBRATION_FRAMES) -> SelfCalibration | None:
    """The camera from the chosen walker's head and foot points over ``frames`` frames from
    the first one tracked, past the last one where the video goes on
    (:func:`~silpose.engine.selfcalib.calibrate_from_walker`), the walker taken as tall as
    ``model``; None when too few frames show the walker."""
    follow = SubjectTracker(SubjectConfig(min_area=extractor.min_area))
    heads, feet = [], []
    first = next(iter(source)).index     # the roi's frame; the walk goes on past the frames tracked
    walk = (f for f in whole_source(source) if f.index >= first)
    for k, frame in zip(range(frames), walk):
        foreground = extractor.segment(frame.image) if frame.mask is None else frame.mask
        mask, state = follow.choose(foreground, frame.image, None, roi if k == 0 else None)
        points = head_foot(mask) if state.state == "tracking" else None
        if points is not None:
            heads.append(points[0])
            feet.append(points[1])
    if len(heads) < 4:
        return None
    stature = float(np.ptp(model.mesh(model.rest_pose()).vertices[:, 1]))
    try:
        return calibrate_from_walker(heads, feet, *source.size, person_height=stature)
    except ValueError:
        return None
