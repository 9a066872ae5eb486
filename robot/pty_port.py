"""The device side of a pseudo-terminal: what the rig (and tests) speak through.

`PtyPort` owns a pty master; the client opens `path` (a stable symlink to the current
/dev/pts/N, or the slave itself) with pyserial like any serial port. `unplug()` closes
the master, so the client's next read fails as when a USB adapter is pulled, and
`replug()` makes a new pty and points the symlink at it (its /dev/pts number may differ:
clients that must ride through an unplug open the symlink).
"""

from __future__ import annotations

import errno
import os
import threading
import tty
from pathlib import Path


class PtyPort:
    """A pty master with non-blocking reads and writes (bytes a full buffer cannot take
    are dropped and counted: a device does not wait for its host)."""

    def __init__(self, link_path: str | Path | None = None) -> None:
        self.link_path = Path(link_path) if link_path is not None else None
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self.pty_name = ""
        self.dropped_bytes = 0
        self.unplugs = 0
        self._open()

    @property
    def path(self) -> str:
        """What a client passes to pyserial: the stable link if any, else the pty."""
        return str(self.link_path) if self.link_path is not None else self.pty_name

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)          # no echo, no CR/LF translation: a plain byte pipe
        os.set_blocking(master, False)
        name = os.ttyname(slave)
        with self._lock:
            self._master, self._slave, self.pty_name = master, slave, name
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(name)
            os.replace(tmp, self.link_path)

    def _close(self) -> None:
        with self._lock:
            fds = (self._master, self._slave)
            self._master = self._slave = None
        for fd in fds:
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass

    def unplug(self) -> None:
        """Close the pty: the client sees its port fail; the link is gone until replug.

        The link goes first: once the pty is closed its /dev/pts number is free for any
        process, and a client reopening the link in between would reach that stranger."""
        if self._master is None:
            return
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)
        self._close()
        self.unplugs += 1

    def replug(self) -> None:
        if self._master is None:
            self._open()

    def close(self) -> None:
        if self.link_path is not None:  # first, as in unplug
            self.link_path.unlink(missing_ok=True)
        self._close()

    def write(self, data: bytes) -> int:
        """Write what the pty takes now; the rest is dropped (counted). 0 when unplugged."""
        with self._lock:
            fd = self._master
            if fd is None:
                return 0
            try:
                n = os.write(fd, data)
            except BlockingIOError:
                n = 0
            except OSError as err:
                if err.errno not in (errno.EIO, errno.EAGAIN):
                    raise
                n = 0
        self.dropped_bytes += len(data) - n
        return n

    def read(self, max_bytes: int = 4096) -> bytes:
        """What the client sent, without waiting (b'' when nothing or unplugged)."""
        with self._lock:
            fd = self._master
            if fd is None:
                return b""
            try:
                return os.read(fd, max_bytes)
            except (BlockingIOError, InterruptedError):
                return b""
            except OSError as err:
                if err.errno == errno.EIO:  # no client has the slave open (we do: rare)
                    return b""
                raise

    def fileno(self) -> int | None:
        return self._master

    def __enter__(self) -> PtyPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
