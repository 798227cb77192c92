"""The MCAP run log: one file per tracking run, written frame by frame.

Split by role, as mcap-python is: :mod:`.schema` (channels, JSON schemas,
records), :mod:`.encode` (Foxglove protobuf messages), :mod:`.writer`
(:class:`RunLog`, its writer thread and what a crash leaves), :mod:`.reader`
(:func:`read_log`) and :mod:`.summary` (:func:`log_summary`).

Channels: ``/config`` (the run's metadata, once); per view (``camera`` in a
single-view run) ``/<view>/image``, ``/<view>/silhouette`` and
``/<view>/overlay`` (``foxglove.CompressedImage``), ``/<view>/calibration``
(``foxglove.CameraCalibration``) and ``/<view>/annotations``
(``foxglove.ImageAnnotations``); ``/model/scene`` (``foxglove.SceneUpdate``),
``/model/transforms`` (``foxglove.FrameTransforms``: the joints, the cameras and
a z-up ``floor``), ``/ground_truth`` and ``/fit`` (JSON). Each message is
stamped with the frame's time in the video and its index (the MCAP ``sequence``
field). The same metadata is also an MCAP metadata record named ``silpose``.
"""

from .reader import LogError, LogMessage, LogReader, LogWarning, read_log
from .schema import (CAMERA_FRAME, CHANNELS, FAILURE_STATUSES, FIT_SCHEMA, IMAGE_KINDS, QUEUED_FRAMES,
                     VIEW_CHANNELS, Annotations, Calibration, Ellipsoid, FrameRecord, Joint, LogFrame,
                     ViewRecord, channel, view_topic)
from .summary import log_summary
from .writer import LogWriteError, RunLog

__all__ = ["CAMERA_FRAME", "CHANNELS", "FAILURE_STATUSES", "FIT_SCHEMA", "IMAGE_KINDS", "QUEUED_FRAMES",
           "VIEW_CHANNELS", "Annotations", "Calibration", "ViewRecord", "channel", "view_topic", "Ellipsoid",
           "FrameRecord", "Joint", "LogError", "LogFrame", "LogMessage", "LogReader", "LogWarning",
           "LogWriteError", "RunLog", "log_summary", "read_log"]
