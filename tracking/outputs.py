"""Output safety: an output never replaces an input, nor an existing file unasked, nor a log being written.

:func:`check_outputs` runs before anything is opened for writing, once every
argument has been checked: it compares each output with each input as files
(real paths, and device and inode, so that a hard or symbolic link to an input
counts as that input) and refuses an output that exists unless ``overwrite``
(the CLI's ``--overwrite``, as ffmpeg's ``-y``). :func:`lock_output` opens an
output for writing under an exclusive advisory lock (``flock``), taken before
the file is truncated and held until it is closed, so that a second writer is
refused with a clear error instead of interleaving two runs in one file.

What is refused
---------------
* an output that is one of the inputs (a video, a folder's image, a pose or
  camera file, a background image, the log being exported), also through links;
* two outputs that are the same file;
* an output that exists, unless ``overwrite``; a folder, always;
* a second writer of a log while the first holds it (the first is untouched).

Examples
--------
>>> import tempfile, os
>>> d = tempfile.mkdtemp()
>>> video = os.path.join(d, "walk.avi"); open(video, "wb").close()
>>> check_outputs([os.path.join(d, "run.mcap")], [video])
>>> try:
...     check_outputs([video], [video], overwrite=True)
... except UserError as exc:
...     print(exc.param)
output
"""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO, Iterable

from silpose.errors import UserError

__all__ = ["check_outputs", "inputs_of", "lock_output", "paths_in"]

PathLike = str | os.PathLike


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()  # follows symbolic links
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    ida = _identity(a)
    return ida is not None and ida == _identity(b)


def check_outputs(outputs: Iterable[PathLike], inputs: Iterable[PathLike | None] = (), *,
                  overwrite: bool = False, param: str = "output") -> None:
    """Refuse outputs that are inputs, each other, folders, or existing files (unless ``overwrite``).

    Parameters
    ----------
    outputs
        Files about to be written.
    inputs
        Files read by the same command (``None`` entries are skipped).
    overwrite
        Allow replacing an existing output that is not an input.
    param
        The parameter named in the message (the CLI maps it to its flag).

    Raises
    ------
    UserError
        One line naming the output and what it would destroy; nothing is touched.
    """
    outs = [Path(p) for p in outputs]
    ins = [Path(p) for p in inputs if p is not None]
    for i, out in enumerate(outs):
        for src in ins:
            if _same(out, src):
                also = "" if out.resolve() == src.resolve() else f" (the same file as {src})"
                raise UserError(f"{param} {out} is an input of this command{also}; "
                                f"choose another file", param=param)
        for other in outs[:i]:
            if _same(out, other):
                raise UserError(f"{param} {out} is given twice", param=param)
        if out.is_dir():
            raise UserError(f"{param} {out} is a folder", param=param)
        # a device (/dev/null) or a pipe is written to, not replaced
        if (out.is_file() or (out.is_symlink() and not out.exists())) and not overwrite:
            raise UserError(f"{param} {out} exists; pass overwrite to replace it", param=param)


def inputs_of(source) -> list[Path]:
    """The files a frame source reads: a folder's images, a video's file, those of each view
    of a multi-view source; none for the demo."""
    if getattr(source, "sources", None) is not None:
        return [p for view in source.sources for p in inputs_of(view)]
    files = getattr(source, "files", None)
    if files is not None:
        return [Path(f) for f in files]
    path = getattr(source, "path", None)
    return [Path(path)] if path is not None else []


def paths_in(*values) -> list[Path]:
    """The file paths among ``values`` (and in lists or tuples of them); arrays, cameras
    and ``None`` are not files."""
    out = []
    for v in values:
        if isinstance(v, (str, os.PathLike)):
            out.append(Path(v))
        elif isinstance(v, (list, tuple)):
            out.extend(paths_in(*v))
    return out


def lock_output(path: PathLike, *, param: str = "output") -> BinaryIO:
    """Open ``path`` for writing under an exclusive lock, then empty it.

    The lock (``fcntl.flock``, non-blocking) is taken before the file is
    truncated, so a second writer fails without harming the first one's file;
    it lasts until the returned file is closed (or the process ends).

    Raises
    ------
    UserError
        Another process holds the lock, or the file cannot be opened.
    """
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o666)
    except OSError as exc:
        raise UserError(f"cannot write {param} {path}: {exc.strerror or exc}", param=param) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise UserError(f"{param} {path} is being written by another process; "
                        f"wait for it or choose another file", param=param) from None
    if stat.S_ISREG(os.fstat(fd).st_mode):  # a device (/dev/full) has nothing to empty
        os.ftruncate(fd, 0)
    return os.fdopen(fd, "wb")
