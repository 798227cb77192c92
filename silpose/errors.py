"""Errors the library raises for bad input, shared by every layer.

The command line turns a :class:`UserError` into one line ``silpose: error: ...``
and exit status 2; library code raises it and never imports the CLI. Messages
name the library's parameters (``start``, ``frames``); the CLI maps them to its
flags (``--start``, ``--frames``) with :func:`UserError.for_flags`.

Examples
--------
>>> from silpose.errors import UserError
>>> str(UserError("start must be a whole number >= 0, got -1"))
'start must be a whole number >= 0, got -1'
"""

from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input (a file, a value), reported as one line.

    ``param`` names the parameter at fault, when there is one, so that a front
    end can say it its own way (the CLI as a flag).
    """

    def __init__(self, message: str, *, param: str | None = None):
        super().__init__(message)
        self.param = param
