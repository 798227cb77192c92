"""Ground truth from captured human motion: clips, retargeting, and a multi-view source.

``open_source("mocap:walk", views=4)`` opens :class:`MocapSource`; the clips
come from the installed ``pybullet`` (the ``mocap`` extra).
"""

from .clips import clip_names, load_clip
from .retarget import Retarget, retarget
from .scene import ring_cameras
from .source import MocapSource, subject_body

__all__ = ["MocapSource", "Retarget", "clip_names", "load_clip", "retarget", "ring_cameras", "subject_body"]
