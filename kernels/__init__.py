"""Taichi primitives: numpy in, numpy out. Imports nothing else of silpose."""

from . import runtime

__all__ = ["runtime"]
