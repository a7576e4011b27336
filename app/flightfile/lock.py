"""The files around a flight being written: its lock, the final rename, and fsync.

A writer holds an exclusive ``flock`` on ``FILE.h5.lock`` (:class:`WriteLock`) from before its
``.part`` exists until it is done, so a second writer and ``recover`` refuse a flight still
being written (:func:`check_not_written`). :func:`publish` gives a finished ``.part`` its final
name without ever replacing a file unless asked.
"""

from __future__ import annotations

import errno
import fcntl
import os
import pathlib

from .schema import FlightFileError, h5err, part_path


def datasync(path: pathlib.Path) -> None:
    """Write a file's data to the disk now (its metadata waits for :func:`fsync`); best effort."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            getattr(os, "fdatasync", os.fsync)(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def fsync(path: pathlib.Path) -> None:
    """Push a file (and its directory entry) to the disk; best effort."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def lock_path(path: pathlib.Path) -> pathlib.Path:
    """The lock file of a flight being written to ``path``: ``path.lock`` (``FILE.h5.lock``)."""
    return path.with_name(path.name + ".lock")


def _lock_of_part(part: pathlib.Path) -> pathlib.Path | None:
    """The lock file of the writer of ``part`` (``FILE.h5.part`` -> ``FILE.h5.lock``); None
    for a file without the ``.part`` suffix."""
    if not part.name.endswith(".part") or len(part.name) == len(".part"):
        return None
    return lock_path(part.with_name(part.name[: -len(".part")]))


def _same_file(fd: int, path: pathlib.Path) -> bool:
    """Is ``path`` still the file open as ``fd`` (not deleted or replaced meanwhile)?"""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _lock_holder(fd: int) -> str:
    """`` (process N)`` from the pid the lock's holder wrote in it, or ``""``."""
    try:
        pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (process {pid})" if pid.isdigit() else ""


def _still_written(part: pathlib.Path, holder: str, fix: str) -> FlightFileError:
    return FlightFileError(f"{part}: a flight is still being written to it{holder}; {fix}")


class WriteLock:
    """The lock a flight holds on its output path for as long as it is being written.

    An exclusive ``flock`` on ``FILE.h5.lock`` beside the ``.part``, taken by the process that
    creates the writer, before the ``.part`` exists. A :class:`BackgroundFlightWriter` hands
    the same open file to its child, so the lock lasts while either process lives: a second
    writer to the same path and :func:`recover` of its ``.part`` see it and refuse. The kernel
    drops the lock when both are gone, however they end (SIGKILL included); the file itself
    is deleted at :meth:`release`, and one left by a killed run is only a name (no lock).

    Parameters
    ----------
    path : pathlib.Path
        The flight's final path.
    fd : int, optional
        An open descriptor of the lock file that already holds the lock (in the child).
    """

    def __init__(self, path: pathlib.Path, fd: int | None = None):
        self.path = lock_path(path)
        self.fd = -1
        if fd is not None:
            self.fd = fd
            return
        part = part_path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FlightFileError(f"{path.parent}: cannot create the directory ({h5err(exc)}); "
                                  f"choose another output path") from None
        for _ in range(100):  # another writer may delete the file between our open and flock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise FlightFileError(f"{self.path}: cannot create the lock file ({h5err(exc)}); "
                                      f"check the output path and its permissions") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _lock_holder(fd)
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    raise _still_written(part, holder, "wait for that run to end, or choose another output path "
                                                       "with -o") from None
                return  # no locks on this file system: write unlocked
            if _same_file(fd, self.path):
                break
            os.close(fd)
        else:
            return
        self.fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass

    def release(self) -> None:
        """Delete the lock file (if it is still ours) and close it: the lock goes once every
        process sharing it has closed it (idempotent)."""
        if self.fd < 0:
            return
        if _same_file(self.fd, self.path):
            try:
                self.path.unlink()
            except OSError:
                pass
        try:
            os.close(self.fd)
        except OSError:
            pass
        self.fd = -1


def check_not_written(part: pathlib.Path, fix: str, remove_stale: bool = False) -> None:
    """Raise :class:`FlightFileError` if a writer holds the lock of ``part``; with
    ``remove_stale``, delete a lock file nobody holds (left by a killed run)."""
    lock = _lock_of_part(part)
    if lock is None:
        return
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return  # no lock file: no writer (every writer creates it before its .part)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                raise _still_written(part, _lock_holder(fd), fix) from None
            return
        if remove_stale and _same_file(fd, lock):
            try:
                lock.unlink()
            except OSError:
                pass
    finally:
        os.close(fd)


def _numbered_path(path: pathlib.Path, n: int) -> pathlib.Path:
    """``FILE-n.h5`` beside ``FILE.h5``."""
    return path.with_name(f"{path.stem}-{n}{path.suffix}")


def publish(part: pathlib.Path, path: pathlib.Path, overwrite: bool) -> pathlib.Path:
    """Give the finished ``part`` its final name; return that name.

    With ``overwrite``, one atomic ``os.replace``. Otherwise never replaces a file: a hard
    link to ``path`` (which fails if anything appeared there since the run started), then the
    ``.part`` is unlinked; if ``path`` is taken, the flight gets the first free
    ``FILE-2.h5``, ``FILE-3.h5``... instead. On a file system without hard links: a check,
    then ``os.replace`` (not atomic against another process creating the name meanwhile).
    """
    if overwrite:
        os.replace(part, path)
        return path
    target, n = path, 2
    while True:
        try:
            os.link(part, target)
        except FileExistsError:
            pass
        except OSError:
            if not os.path.lexists(target):
                os.replace(part, target)
                return target
        else:
            os.unlink(part)
            return target
        if n > 10_000:
            raise FileExistsError(errno.EEXIST, f"{path} and {n - 2} numbered names beside it exist")
        target, n = _numbered_path(path, n), n + 1
