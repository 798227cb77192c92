"""Sources, tracker, MCAP logs, benchmarks and the ``silpose`` command line."""

from .log import log_summary, read_log  # light: mcap, cv2 and protobuf load on first use

__all__ = ["log_summary", "read_log"]
