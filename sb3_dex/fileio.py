"""Crash-safe writing of the files the project produces (demo caches, result files, reports, checkpoints).

Every writer goes through :func:`atomic_write`: the content is written to a temporary file in the destination's
folder, flushed and fsynced, then renamed over the destination. A process killed at any moment therefore leaves
either the old file or the new one, never a half-written file that a later run would trust.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from filelock import FileLock


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path`` for writing; on success it replaces ``path`` atomically.

    On any exception the temporary file is removed and ``path`` is left untouched.

    :param path: destination
    :param mode: ``"wb"`` or ``"w"``
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write supports modes 'wb' and 'w', got {mode!r}")
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, dest)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise
    _fsync_dir(dest.parent)


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (best effort: not every file system allows opening a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    with atomic_write(path, "w") as handle:
        json.dump(obj, handle, indent=2, sort_keys=True)
        handle.write("\n")


def atomic_save(path: str | os.PathLike[str], save: Callable[[Any], object]) -> None:
    """Call ``save(file_object)`` on a temporary file and move it to ``path`` atomically.

    Works with any writer that accepts a binary file object, e.g. ``model.save``, ``np.savez`` or ``torch.save``.
    """
    with atomic_write(path, "wb") as handle:
        save(handle)


def file_lock(path: str | os.PathLike[str], timeout: float = -1) -> FileLock:
    """An inter-process lock guarding ``path`` (the lock file is ``path + ".lock"``)."""
    lock_path = Path(f"{os.fspath(path)}.lock")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(lock_path, timeout=timeout)
