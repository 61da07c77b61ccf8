"""Files written so that nothing is ever lost or half-written: each is written to a temporary
name in the same folder, flushed to disk (fsync) and renamed into place (atomic on POSIX); on
any failure (or Ctrl-C) the temporary file is removed and the target is as it was.

:class:`StoreError` is the one-line error of the run folder's I/O (the file and why).
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from coforce.errors import CoforceError

__all__ = [
    "StoreError",
    "atomic_write",
    "staged_file",
    "fsync_file",
    "fsync_dir",
    "check_writable",
    "describe_os_error",
]


class StoreError(CoforceError):
    """A run folder or one of its files cannot be written (one line: the file and why)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def fsync_file(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path) -> None:
    """Make a rename in ``path`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file next to ``path``, fsync it, rename it onto ``path``.
    On any failure (or Ctrl-C) the temporary file is removed and ``path`` is as it was."""
    with staged_file(path, suffix=".tmp", make_parents=False) as tmp:
        write(tmp)


@contextmanager
def staged_file(path: Path, *, suffix: str | None = None, make_parents: bool = True):
    """Yield a temporary path next to ``path`` (by default with the same suffix, for writers
    that choose the format from the file name, e.g. matplotlib); on success it is fsynced and
    renamed onto ``path``, on any failure (or Ctrl-C) removed, ``path`` left as it was."""
    path = Path(path)
    if make_parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=path.suffix if suffix is None else suffix, dir=path.parent
    )
    os.close(fd)
    try:
        os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; give the usual permissions
        yield Path(tmp)
        fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def describe_os_error(exc: OSError) -> str:
    """Why an OSError happened, in a few words (its strerror), for one-line messages."""
    return exc.strerror or str(exc) or type(exc).__name__


def check_writable(out_dir: Path) -> None:
    """Raise :class:`StoreError` (one line) if run folders cannot be made under ``out_dir``,
    before anything is run or written: the nearest existing folder on its path must be a
    folder this process may write into."""
    out_dir = Path(out_dir)
    probe = out_dir.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise StoreError(f"{out_dir}: cannot be the output folder: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        what = (
            "the output folder"
            if probe == out_dir.absolute()
            else f"{probe}, where it would be made,"
        )
        raise StoreError(
            f"{out_dir}: cannot write here: {what} is not writable (permission denied)"
        )
