"""The run log's channels and their schemas, and the records written and read.

Every channel a run log may hold is :func:`channel` of its topic (schema name,
encoding): Foxglove's well-known protobuf schemas where one fits, JSON Schema
for our own (:data:`FIT_SCHEMA`, ...). ``/fit`` is the last message of every
frame, so a frame is present in a file exactly when its ``/fit`` message is.

Each camera (view) of a run has its own topics, ``/<view>/image``,
``/<view>/silhouette``, ``/<view>/overlay``, ``/<view>/annotations`` and
``/<view>/calibration`` (:data:`VIEW_CHANNELS`); a single-view run's view is
called ``camera``. A view's name is also the frame_id of its images and its
calibration (a :class:`Calibration` per frame, stamped like the images, as
Foxglove pairs them), and its frame in ``/model/transforms`` places the camera
in ``world`` (whose parent ``floor`` is the same world with z up, for
Foxglove's 3D panel); ``/<view>/annotations`` (:class:`Annotations`) draws on
its images. The scene is in ``world``. :data:`CHANNELS` lists a single-view
run's channels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

__all__ = ["CAMERA_FRAME", "CHANNELS", "FAILURE_STATUSES", "FIT_SCHEMA", "IMAGE_KINDS", "QUEUED_FRAMES",
           "VIEW_CHANNELS", "Annotations", "Calibration", "ChannelSpec", "Ellipsoid", "FrameRecord", "Joint",
           "LogFrame", "ViewRecord", "channel", "view_topic"]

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
        "energy": {"type": ["number", "null"], "description": "final total energy (null: no fit)"},
        "terms": {"type": "object", "additionalProperties": {"type": ["number", "null"]},
                  "description": "final value of each energy term, by name"},
        "iterations": {"type": "integer"},
        "lambda": {"type": ["number", "null"], "description": "final Levenberg-Marquardt damping"},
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

#: The name of a single-view run's view: its topics' prefix and its images' frame_id.
CAMERA_FRAME = "camera"
#: Each view's channels, by kind: (schema, encoding); the topic is ``/<view>/<kind>``.
VIEW_CHANNELS = {
    "calibration": ("foxglove.CameraCalibration", "protobuf"),
    "image": ("foxglove.CompressedImage", "protobuf"),
    "annotations": ("foxglove.ImageAnnotations", "protobuf"),
    "silhouette": ("foxglove.CompressedImage", "protobuf"),
    "overlay": ("foxglove.CompressedImage", "protobuf"),
}
#: The image channels of a view, by the name of the :class:`ViewRecord` field they hold.
IMAGE_KINDS = ("image", "silhouette", "overlay")
_RUN_CHANNELS = (
    ChannelSpec("/config", "silpose.Config", "json"),
    ChannelSpec("/model/scene", "foxglove.SceneUpdate", "protobuf"),
    ChannelSpec("/model/transforms", "foxglove.FrameTransforms", "protobuf"),
    ChannelSpec("/ground_truth", "silpose.GroundTruth", "json"),
    ChannelSpec("/fit", "silpose.Fit", "json"),
)


def view_topic(view: str, kind: str) -> str:
    """The topic of one of a view's channels, ``/<view>/<kind>``.

    Examples
    --------
    >>> view_topic("camera", "overlay")
    '/camera/overlay'
    """
    if kind not in VIEW_CHANNELS:
        raise ValueError(f"unknown view channel {kind!r}; choose from {', '.join(VIEW_CHANNELS)}")
    return f"/{view}/{kind}"


def channel(topic: str) -> ChannelSpec:
    """The channel of ``topic``: a run channel, or one of a view's (``/<view>/<kind>``).

    Examples
    --------
    >>> channel("/cam_2/silhouette").schema
    'foxglove.CompressedImage'
    """
    for spec in _RUN_CHANNELS:
        if spec.topic == topic:
            return spec
    view, _, kind = topic.strip("/").rpartition("/")
    if view and "/" not in view and kind in VIEW_CHANNELS:
        return ChannelSpec(topic, *VIEW_CHANNELS[kind])
    raise KeyError(f"no run-log channel {topic!r}")


#: The channels of a single-view run, by topic.
CHANNELS: dict[str, ChannelSpec] = {c.topic: c for c in (
    *_RUN_CHANNELS[:1], *(channel(view_topic(CAMERA_FRAME, k)) for k in VIEW_CHANNELS), *_RUN_CHANNELS[1:])}
#: Frames that may wait for a log's writer thread; ``write_frame`` blocks beyond.
QUEUED_FRAMES = 2


@dataclass(frozen=True)
class Ellipsoid:
    """A body part drawn as an ellipsoid: world pose (4×4), semi-axes (m), RGBA in [0, 1]."""

    name: str
    pose: np.ndarray
    semi_axes: Sequence[float]
    colour: Sequence[float] = (0.8, 0.8, 0.8, 1.0)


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
class ViewRecord:
    """One view's part of a frame: its name (topics' prefix, images' frame_id), images
    (BGR uint8 ``(H, W, 3)``, the silhouette a bool ``(H, W)`` mask), calibration
    (written with every frame) and annotations (with the frames whose images are).

    ``overlay`` and ``annotations`` may also be functions of no arguments that make
    them: the log's writer thread calls them, so that drawing (OpenCV, which lets go
    of the GIL) overlaps the tracker's next frame. They must not touch Taichi, which
    is not thread-safe, nor anything the caller changes later."""

    name: str = CAMERA_FRAME
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | Callable[[], np.ndarray] | None = None
    calibration: Calibration | None = None
    annotations: Annotations | Callable[[], Annotations] | None = None


@dataclass
class FrameRecord:
    """Everything logged for one frame. Only ``index``, ``time_s`` and ``fit`` are required.

    ``fit`` follows :data:`FIT_SCHEMA` (``index`` must equal the record's) and is
    written as given; ``views`` holds each camera's :class:`ViewRecord`.
    """

    index: int
    time_s: float
    fit: dict
    views: list = field(default_factory=list)  # of ViewRecord
    parts: Sequence[Ellipsoid] = ()
    joints: Sequence[Joint] = ()
    ground_truth: dict | None = None


@dataclass
class LogFrame:
    """One frame read back from a run log; one view's images only when asked for and present."""

    index: int
    time_s: float
    fit: dict
    ground_truth: dict | None = None
    image: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    overlay: np.ndarray | None = None
