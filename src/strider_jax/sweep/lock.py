"""One writer per output folder: an exclusive ``fcntl.flock`` lock on ``DIR/.strider.lock``.

A sweep, refinement or robustness run holds the lock of its output folder for its whole
life. The lock file records who holds it (JSON: ``pid``, ``host``, ``started``,
``command``, the run ``token``), so a second run on the same folder is refused at once
with a message naming the holder (:class:`FolderInUse`, a ``ValueError``).

Stale locks: the kernel drops a ``flock`` when its process dies, SIGKILL included, so a
lock file whose lock is free was left by a killed run; the next run takes it over (and
says whose it was). Taking over is safe because the kernel grants the lock to one process
only; after ``flock`` the holder checks that the path still names the file it locked
(a releasing holder unlinks it), else it retries on the new file.

Distributed runs (several processes of ONE run on a shared folder): process 0 holds
``.strider.lock``; its run token is broadcast, and every other process ``i`` checks the
token in the lock file and holds its own member lock ``.strider.lock.p<i>`` for its
life (:func:`join_run`), since process 0 may finish first. A new run takes
``.strider.lock`` and then refuses the folder while any member lock is held; free
member locks are stale and removed. On NFS, Linux emulates ``flock`` with POSIX
byte-range locks, which the server also drops when a client dies.

Host-only code; nothing here is traced.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import secrets
import socket
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = ["LOCK_FILE", "FolderInUse", "FolderLock", "lock_folder", "join_run", "holder"]

LOCK_FILE = ".strider.lock"
_MEMBER_PREFIX = LOCK_FILE + ".p"


class FolderInUse(ValueError):
    """The output folder is locked by another running process."""


def _now() -> str:
    import datetime as _dt

    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _describe(info: dict[str, Any]) -> str:
    if not info:
        return "another process (its lock record is unreadable)"
    who = f"process {info.get('pid', '?')} on {info.get('host', '?')}"
    if info.get("pid") == os.getpid() and info.get("host") == socket.gethostname():
        who = f"this process ({info.get('pid')})"
    cmd = info.get("command")
    since = info.get("started")
    return who + (f" ({cmd})" if cmd else "") + (f" since {since}" if since else "")


def _read(fd: int) -> dict[str, Any]:
    for _ in range(20):  # the holder writes its record right after locking
        try:
            data = os.pread(fd, 65536, 0)
            if data:
                info = json.loads(data)
                return info if isinstance(info, dict) else {}
        except (OSError, ValueError):
            pass
        time.sleep(0.01)
    return {}


def holder(folder: str | Path) -> dict[str, Any] | None:
    """The record of the process holding ``folder``'s lock, or None if it is free."""
    path = Path(folder) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


class _Flock:
    """One exclusive, non-blocking ``flock`` on ``path`` with a JSON record inside."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None
        self.previous: dict[str, Any] = {}

    def acquire(self, record: dict[str, Any], what: str) -> None:
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                info = _read(fd)
                os.close(fd)
                raise FolderInUse(f"{what} is in use by {_describe(info)}; wait for it to "
                                  "finish or stop it (a killed run's lock is taken over "
                                  "automatically)") from None
            except OSError as err:
                os.close(fd)
                if err.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                    print(f"strider: warning: cannot lock {what} ({err.strerror}); make sure "
                          "no other run writes into it", file=sys.stderr)
                    self.fd = None
                    return
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # a releasing holder unlinked it between our open and flock
                os.close(fd)
                continue
            self.previous = _read_now(fd)
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
            self.fd = fd
            return
        raise OSError(f"could not lock {self.path}: it keeps being replaced")

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self.fd)  # closing drops the flock
        self.fd = None


def _read_now(fd: int) -> dict[str, Any]:
    try:
        data = os.pread(fd, 65536, 0)
        info = json.loads(data) if data else {}
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


class FolderLock:
    """The exclusive lock of an output folder, held from :meth:`acquire` to :meth:`release`.

    Args:
        folder: the output folder (created if missing; removed again on release if this
            lock created it and it is still empty).
        command: what holds it, for the refusal message (default: the command line).
        quiet: no message when a stale lock is taken over.

    Attributes:
        token: the run token (random 62-bit int) that distributed members check.
    """

    def __init__(self, folder: str | Path, command: str | None = None,
                 quiet: bool = False) -> None:
        self.folder = Path(folder)
        self.command = command or " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
        self.quiet = quiet
        self.token = secrets.randbits(62)
        self._main = _Flock(self.folder / LOCK_FILE)
        self._created = False

    def record(self, **extra: Any) -> dict[str, Any]:
        """The JSON record written into the lock file."""
        return {"pid": os.getpid(), "host": socket.gethostname(), "started": _now(),
                "command": self.command, "token": self.token, **extra}

    def acquire(self) -> FolderLock:
        """Take the lock, or raise :class:`FolderInUse` naming the process holding it.

        Raises:
            FolderInUse: another process holds the folder's lock or a member lock of a
                distributed run still running there.
            ValueError: ``folder`` exists and is not a directory.
        """
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(f"{str(self.folder)!r} exists and is not a directory")
        self._created = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        what = repr(str(self.folder))
        try:
            self._main.acquire(self.record(), what)
            self._check_members(what)
        except BaseException:
            self.release()
            raise
        old = self._main.previous
        if old and not self.quiet:
            print(f"strider: took over the stale lock of {_describe(old)} (not running)",
                  file=sys.stderr)
        return self

    def _check_members(self, what: str) -> None:
        for path in sorted(self.folder.glob(_MEMBER_PREFIX + "*")):
            member = _Flock(path)
            try:
                member.acquire({}, what)
            except FolderInUse as err:
                raise FolderInUse(f"{err} (process {path.name[len(_MEMBER_PREFIX):]} of a "
                                  "distributed run)") from None
            member.release()  # stale: its process is gone

    def release(self) -> None:
        """Drop the lock (and the folder, if this lock created it and it is empty)."""
        self._main.release()
        if self._created:
            with contextlib.suppress(OSError):
                self.folder.rmdir()  # only succeeds while empty
            self._created = False

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def lock_folder(folder: str | Path, command: str | None = None,
                quiet: bool = False) -> FolderLock:
    """A :class:`FolderLock` on ``folder``, to use as a context manager::

        with lock_folder(out, "strider refine"):
            ...  # write into out
    """
    return FolderLock(folder, command, quiet)


class _Member:
    """A distributed member's own lock (:func:`join_run`)."""

    def __init__(self, flock: _Flock) -> None:
        self._flock = flock

    def release(self) -> None:
        self._flock.release()


def join_run(folder: str | Path, token: int, index: int) -> _Member:
    """Process ``index`` > 0 of a distributed run joins the lock held by its process 0.

    Checks that ``folder``'s lock carries the run's ``token`` (so the folder is the same
    one, on a shared file system) and holds the member lock ``.strider.lock.p<index>``.

    Raises:
        ValueError: the lock is not held by this run's process 0.
    """
    folder = Path(folder)
    what = repr(str(folder))
    try:
        fd = os.open(folder / LOCK_FILE, os.O_RDONLY)
    except FileNotFoundError:
        fd = None
    info = {} if fd is None else _read(fd)
    if fd is not None:
        os.close(fd)
    if info.get("token") != token:
        raise ValueError(f"process {index}: {what} is not locked by process 0 of this run "
                         f"(lock record: {_describe(info) if info else 'none'}); the results "
                         "directory must be on a file system shared by every process")
    flock = _Flock(folder / f"{_MEMBER_PREFIX}{index}")
    lock = FolderLock(folder)
    flock.acquire(lock.record(token=token, process=index), what)
    return _Member(flock)
