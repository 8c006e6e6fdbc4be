"""Crash-safe writing of the files the project produces (demo caches, result files, reports, checkpoints).

Every writer goes through :func:`atomic_write`: the content is written to a temporary file in the destination's
folder, flushed and fsynced, then renamed over the destination. A process killed at any moment therefore leaves
either the old file or the new one, never a half-written file that a later run would trust. The file gets the
permissions any other file of the process would get (``0666`` less the umask), so a shared results folder stays
shared. A temporary file is named after its destination, host and process (``.NAME.<pid>@<host>.<random>.tmp``):
the next write to the same destination removes the ones a killed process of this host left behind.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from filelock import FileLock

_HOST = socket.gethostname().replace(os.sep, "_")
#: temporary files of versions that did not name their writer: older than this, no write can still be going on
UNNAMED_TEMPORARY_MAX_AGE_S = 86_400.0
_umask_lock = threading.Lock()


def process_umask() -> int:
    """The process's umask (read without changing it where ``/proc`` allows)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _temporary_prefix(dest: Path) -> str:
    return f".{dest.name}."


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Delete the temporary files of :func:`atomic_write` to ``path`` whose writer (a process of this host) is gone,
    and those of older versions (no writer in the name) not touched for a day.

    :param path: the destination whose temporaries to clean
    :return: the files removed
    """
    dest = Path(path)
    prefix = _temporary_prefix(dest)
    removed = []
    for candidate in dest.parent.glob(f"{glob.escape(prefix)}*.tmp"):
        writer = candidate.name[len(prefix) : -len(".tmp")].rpartition(".")[0]
        pid, _, host = writer.partition("@")
        orphaned = host == _HOST and pid.isdigit() and not pid_alive(int(pid))
        if orphaned or (not writer and _age(candidate) > UNNAMED_TEMPORARY_MAX_AGE_S):
            with contextlib.suppress(FileNotFoundError):
                candidate.unlink()
                removed.append(candidate)
    return removed


def _age(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except FileNotFoundError:
        return 0.0


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path`` for writing; on success it replaces ``path`` atomically.

    On any exception the temporary file is removed and ``path`` is left untouched. The new file has the
    permissions ``0666`` less the process umask, as ``open`` would give it.

    :param path: destination
    :param mode: ``"wb"`` or ``"w"``
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write supports modes 'wb' and 'w', got {mode!r}")
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(dest)
    fd, tmp_name = tempfile.mkstemp(prefix=f"{_temporary_prefix(dest)}{os.getpid()}@{_HOST}.", suffix=".tmp", dir=dest.parent)
    try:
        # mkstemp makes the file private (0600) whatever the umask
        os.fchmod(fd, 0o666 & ~process_umask())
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


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Make sure a file can be written at ``path`` (its folder is created if needed), before any work is spent on it.

    :param path: the file to be written
    :return: the path
    :raises OSError: with a message naming the path when the folder cannot be created or written to, or ``path`` is
        a folder
    """
    dest = Path(path)
    if dest.is_dir():
        raise IsADirectoryError(f"cannot write {dest}: it is a folder")
    check_writable_folder(dest.parent)
    return dest


def check_writable_folder(folder: str | os.PathLike[str]) -> Path:
    """Make sure files can be created in ``folder`` (created if needed): by creating one, as permissions alone do
    not tell (root, read-only mounts, ACLs).

    :param folder: the folder
    :return: the folder
    :raises OSError: with a message naming the folder
    """
    target = Path(folder)
    if target.exists() and not target.is_dir():
        raise NotADirectoryError(f"cannot write to the folder {target}: it is a file, not a folder")
    try:
        target.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".sb3_dex-write-test.", dir=target)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise type(exc)(f"cannot write to the folder {target}: {exc.strerror or exc}") from exc
    return target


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
