"""Model, camera, silhouettes, likelihood and fitting, composed from silpose.kernels."""

from .body import BodyModel
from .camera import Camera
from .projection import ModelProjection, project_model
from .render import draw_model, draw_overlay, render_silhouette

__all__ = ["BodyModel", "Camera", "ModelProjection", "project_model", "draw_model", "draw_overlay",
           "render_silhouette"]
