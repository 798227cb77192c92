"""Sources, tracker, runs, MCAP logs, benchmarks and the ``silpose`` command line."""

_LAZY = {"log_summary": ".log", "read_log": ".log", "track": ".run"}


def __getattr__(name):  # the public names without importing numpy, mcap or the engine up front
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["log_summary", "read_log", "track"]
