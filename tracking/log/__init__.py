"""The MCAP run log: one file per tracking run, written frame by frame.

Split by role, as mcap-python is: :mod:`.schema` (channels, JSON schemas,
records), :mod:`.encode` (Foxglove protobuf messages), :mod:`.writer`
(:class:`RunLog`, its writer thread and what a crash leaves), :mod:`.reader`
(:func:`read_log`) and :mod:`.summary` (:func:`log_summary`).

Channels: ``/config`` (the run's metadata, once), ``/camera/image``,
``/silhouette`` and ``/overlay`` (``foxglove.CompressedImage``),
``/model/scene`` (``foxglove.SceneUpdate``), ``/model/transforms``
(``foxglove.FrameTransforms``), ``/ground_truth`` and ``/fit`` (JSON); each
message is stamped with the frame's time in the video and its index (the MCAP
``sequence`` field). The same metadata is also an MCAP metadata record named
``silpose``.
"""

from .reader import LogError, LogMessage, LogReader, LogWarning, read_log
from .schema import (CHANNELS, FAILURE_STATUSES, FIT_SCHEMA, IMAGE_TOPICS, QUEUED_FRAMES, Ellipsoid,
                     FrameRecord, Joint, LogFrame)
from .summary import log_summary
from .writer import LogWriteError, RunLog

__all__ = ["CHANNELS", "FAILURE_STATUSES", "FIT_SCHEMA", "IMAGE_TOPICS", "QUEUED_FRAMES", "Ellipsoid",
           "FrameRecord", "Joint", "LogError", "LogFrame", "LogMessage", "LogReader", "LogWarning",
           "LogWriteError", "RunLog", "log_summary", "read_log"]
