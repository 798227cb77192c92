"""Taichi primitives: numpy in, numpy out. Imports nothing else of silpose."""

from . import runtime
from .fmm import March, border, collapse, distance_transform, inward_distance, march
from .nearest import nearest_points, nearest_points_batch
from .accumulate import accumulate, gauss_newton, wrench_blocks
from .raster import Raster, RasterBatch, rasterize, signed_area, triangle_pixel_area
from .visible import Incidence, Visibility, incidence, visible_area, visible_nodes
from .sample import sample_field

__all__ = ["runtime", "March", "border", "collapse", "distance_transform", "inward_distance", "march",
           "Raster", "RasterBatch", "rasterize", "signed_area", "triangle_pixel_area",
           "Incidence", "Visibility", "incidence", "visible_area", "visible_nodes", "accumulate", "gauss_newton",
           "wrench_blocks", "sample_field", "nearest_points", "nearest_points_batch"]
