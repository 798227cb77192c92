"""Sources, tracker, runs, MCAP logs, benchmarks and the ``silpose`` command line."""

from .log import log_summary, read_log  # light: mcap, cv2 and protobuf load on first use


def __getattr__(name):  # ``silpose.tracking.track`` without importing the engine up front
    if name == "track":
        from .run import track

        return track
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["log_summary", "read_log", "track"]
