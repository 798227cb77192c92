"""The run log's channels and their schemas, and the records written and read.

Every channel a run log may hold is in :data:`CHANNELS` (topic, schema name,
encoding); Foxglove's well-known protobuf schemas where one fits, JSON Schema
for our own (:data:`FIT_SCHEMA`, ...). ``/fit`` is the last message of every
frame, so a frame is present in a file exactly when its ``/fit`` message is.
Images use frame_id ``camera``, the scene ``world``; ``/camera/calibration``
(a :class:`Calibration` per frame, stamped like the images, as Foxglove pairs
them) and the ``camera`` frame in ``/model/transforms`` place that camera in
``world`` (whose parent ``floor`` is the same world with z up, for Foxglove's 3D
panel), and ``/camera/annotations`` (:class:`Annotations`) draws on its images.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["CAMERA_FRAME", "CHANNELS", "FAILURE_STATUSES", "FIT_SCHEMA", "IMAGE_TOPICS", "QUEUED_FRAMES",
           "Annotations", "Calibration", "ChannelSpec", "Ellipsoid", "FrameRecord", "Joint", "LogFrame"]

FIT_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.Fit",
    "description": "The result of fitting the body model to one frame's silhouette.",
    "type": "object",
    "required": ["index", "param_names", "params"],
    "properties": {
        "index": {"type": "integer", "description": "frame index in the source"},
        "time_s": {"type": "number", "description": "frame time in the source, seconds"},
        "param_names": {"type": "array", "items": {"type": "string"}},
        "params": {"type": "array", "items": {"type": "number"},
                   "description": "fitted parameters, in the order of param_names (m, rad)"},
        "energy": {"type": "number", "description": "final total energy"},
        "terms": {"type": "object", "additionalProperties": {"type": "number"},
                  "description": "final value of each energy term, by name"},
        "iterations": {"type": "integer"},
        "lambda": {"type": "number", "description": "final Levenberg-Marquardt damping"},
        "status": {"type": "string",
                   "description": "e.g. xtol, ftol, max_iterations, recovered, failed, no_person"},
        "iou": {"type": ["number", "null"],
                "description": "intersection over union of model and observed silhouettes"},
        "timings_ms": {"type": "object", "additionalProperties": {"type": "number"},
                       "description": "wall time by stage, milliseconds; their sum is the frame's"},
    },
    "additionalProperties": True,
}

GROUND_TRUTH_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.GroundTruth",
    "description": "The true pose of a synthetic frame (built-in demo).",
    "type": "object",
    "properties": {
        "index": {"type": "integer"},
        "param_names": {"type": "array", "items": {"type": "string"}},
        "params": {"type": "array", "items": {"type": "number"}},
    },
    "additionalProperties": True,
}

CONFIG_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "silpose.Config",
    "description": "Configuration, camera, model and versions of a run.",
    "type": "object",
    "additionalProperties": True,
}

#: Fit statuses counted as tracking failures in :func:`log_summary`.
FAILURE_STATUSES = frozenset({"failed"})


@dataclass(frozen=True)
class ChannelSpec:
    """A channel of the run log: topic, schema name and encodings."""

    topic: str
    schema: str
    encoding: str  # "protobuf" or "json"


def protobuf_classes() -> dict:
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    return {c.DESCRIPTOR.full_name: c for c in (CameraCalibration, CompressedImage, FrameTransforms,
                                                ImageAnnotations, SceneUpdate)}


JSON_SCHEMAS = {s["title"]: s for s in (FIT_SCHEMA, GROUND_TRUTH_SCHEMA, CONFIG_SCHEMA)}

CHANNELS: dict[str, ChannelSpec] = {c.topic: c for c in (
    ChannelSpec("/config", "silpose.Config", "json"),
    ChannelSpec("/camera/calibration", "foxglove.CameraCalibration", "protobuf"),
    ChannelSpec("/camera/image", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/camera/annotations", "foxglove.ImageAnnotations", "protobuf"),
    ChannelSpec("/silhouette", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/overlay", "foxglove.CompressedImage", "protobuf"),
    ChannelSpec("/model/scene", "foxglove.SceneUpdate", "protobuf"),
    ChannelSpec("/model/transforms", "foxglove.FrameTransforms", "protobuf"),
    ChannelSpec("/ground_truth", "silpose.GroundTruth", "json"),
    ChannelSpec("/fit", "silpose.Fit", "json"),
)}
#: The image channels, by the name of the record field they hold.
IMAGE_TOPICS = {"image": "/camera/image", "silhouette": "/silhouette", "overlay": "/overlay"}
#: Frames that may wait for a log's writer thread; ``write_frame`` blocks beyond.
QUEUED_FRAMES = 2
#: The frame_id of the camera's images, calibration and transform.
CAMERA_FRAME = "camera"


@dataclass(frozen=True)
class Ellipsoid:
    """A body part drawn as an ellipsoid: world pose (4×4), semi-axes (m), RGBA in [0, 1]."""

    name: str
    pose: np.ndarray
    semi_axes: Sequence[float]
    color: Sequence[float] = (0.8, 0.8, 0.8, 1.0)


@dataclass(frozen=True)
class Joint:
    """A joint frame: name, parent joint name (``None`` for the root) and world pose (4×4)."""

    name: str
    parent: str | None
    pose: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """A camera as Foxglove's ``CameraCalibration`` holds it, and where it is.

    ``frame_id`` is that of the camera's images; ``K`` the 3×3 intrinsics
    (OpenCV: pixel centres at integers); ``R``, ``t`` map world points into the
    camera frame (x right, y down, z forward) as ``R X + t``; ``D`` the
    ``distortion_model``'s coefficients (zeros: the images are undistorted).
    """

    frame_id: str
    K: np.ndarray
    width: int
    height: int
    R: np.ndarray
    t: np.ndarray
    distortion_model: str = "plumb_bob"
    D: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        for name, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.isfinite(value).all():
                raise ValueError(f"calibration {name} must be finite numbers of shape {shape}")
            object.__setattr__(self, name, value)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"calibration size must be positive, got {self.width}x{self.height}")
        if self.distortion_model not in ("plumb_bob", "rational_polynomial"):
            raise ValueError(f"distortion_model must be plumb_bob or rational_polynomial, "
                             f"got {self.distortion_model!r}")
        object.__setattr__(self, "D", tuple(float(v) for v in self.D))

    @property
    def P(self) -> np.ndarray:
        """The 3×4 projection of the (unrectified, monocular) camera frame: ``K [I | 0]``."""
        return np.hstack([self.K, np.zeros((3, 1))])


@dataclass(frozen=True)
class Annotations:
    """What is drawn over a camera's image, in pixels (OpenCV: pixel centres at integers).

    ``joints`` (J, 2) the joints in front of the camera; ``bones`` (B, 2, 2) the
    end points of each bone; ``contours`` the model's outline and ``observed``
    the fitted silhouette's, each a list of closed polygons (N, 2); ``text`` the
    frame's status.
    """

    joints: np.ndarray
    bones: np.ndarray
    contours: Sequence[np.ndarray] = ()
    observed: Sequence[np.ndarray] = ()
    text: str = ""

    def __post_init__(self):
        joints = np.asarray(self.joints, dtype=np.float64).reshape(-1, 2)
        bones = np.asarray(self.bones, dtype=np.float64).reshape(-1, 2, 2)
        if not (np.isfinite(joints).all() and np.isfinite(bones).all()):
            raise ValueError("annotation joints and bones must be finite")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "bones", bones)
        for name in ("contours", "observed"):
            object.__setattr__(self, name, tuple(np.asarray(c, dtype=np.float64).reshape(-1, 2)
                                                 for c in getattr(self, name)))


@dataclass
class FrameRecord:
    """Everything logged for one frame. Only ``index``, ``time_s`` and ``fit`` are required.

    ``fit`` follows :data:`FIT_SCHEMA` (``index`` must equal the record's) and is
    written as given; images are BGR uint8 ``(H, W, 3)``, the silhouette a bool
    ``(H, W)`` mask. ``calibration`` is written with every frame, ``annotations``
    with the frames whose images are written.
    """

    index: int
    time_s: float
    fit: dict
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | None = None
    parts: Sequence[Ellipsoid] = ()
    joints: Sequence[Joint] = ()
    ground_truth: dict | None = None
    calibration: Calibration | None = None
    annotations: Annotations | None = None


@dataclass
class LogFrame:
    """One frame read back from a run log; images only when asked for and present."""

    index: int
    time_s: float
    fit: dict
    ground_truth: dict | None = None
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | None = None
