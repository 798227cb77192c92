"""Taichi primitives: numpy in, numpy out. Imports nothing else of silpose."""

from . import runtime
from .fmm import March, distance_transform, inward_distance, march

__all__ = ["runtime", "March", "distance_transform", "inward_distance", "march"]
