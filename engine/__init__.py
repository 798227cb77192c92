"""Model, camera, silhouettes, likelihood and fitting, composed from silpose.kernels."""

from .body import BodyModel
from .calibration import load_calibration, save_calibration
from .camera import Camera
from .fit import FitResult, fit_batch, fit_frame
from .metrics import iou, pose_errors
from .likelihood import TERMS
from .optimizer import Evaluation, OptimizeResult, minimize
from .projection import ModelProjection, project_model
from .render import draw_model, draw_overlay, render_silhouette, render_silhouettes
from .search import search_frame
from .silhouette import SilhouetteExtractor, Subject, extract_silhouette, select_subject
from .smoothing import skeleton_smoothing, smooth_silhouette

__all__ = ["BodyModel", "Camera", "FitResult", "fit_batch", "fit_frame", "iou", "pose_errors", "TERMS", "Evaluation",
           "OptimizeResult", "minimize", "ModelProjection", "project_model", "draw_model",
           "draw_overlay", "render_silhouette", "render_silhouettes", "search_frame", "SilhouetteExtractor", "Subject",
           "extract_silhouette", "select_subject", "skeleton_smoothing", "smooth_silhouette",
           "load_calibration", "save_calibration"]
