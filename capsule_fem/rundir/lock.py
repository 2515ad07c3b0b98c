"""One run per directory: an advisory lock (``fcntl.flock``) on ``DIR/.lock``.

The lock file records the holder's pid.  The operating system drops the lock when the
process dies, SIGKILL included, so a stale lock file never blocks a later run.
"""
from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from .names import LOCK

__all__ = ["DirectoryInUse", "DirectoryLock"]


class DirectoryInUse(RuntimeError):
    """Another live process holds the directory's lock (``pid`` as it recorded it)."""

    def __init__(self, directory, pid: str):
        super().__init__(f"{directory} is in use by another run (pid {pid})")
        self.directory, self.pid = directory, pid


class DirectoryLock:
    """The lock of one run directory; ``acquire`` is non-blocking."""

    def __init__(self, directory):
        self.directory = Path(directory)
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self, create: bool = True) -> None:
        """Take the lock, or raise :class:`DirectoryInUse`.  ``create=False`` only checks
        an existing lock file (nothing is written; no lock file: nothing to check)."""
        if self._fd is not None:
            return
        path = self.directory / LOCK
        try:
            fd = os.open(path, os.O_RDWR | (os.O_CREAT if create else 0), 0o644)
        except FileNotFoundError:
            if create:
                raise
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            try:
                pid = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise DirectoryInUse(self.directory, pid) from None
        self._fd = fd

    def write_pid(self) -> None:
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)  # closing the descriptor drops the flock
            finally:
                self._fd = None
