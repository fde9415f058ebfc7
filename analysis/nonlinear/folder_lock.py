"""One run at a time per output folder: a lock on ``DIR/.nlgshimmy.lock`` (``filelock``).

The lock is an OS file lock (``fcntl.flock`` on POSIX), so it is released by the kernel when
the holding process ends in any way, also on SIGKILL: a stale lock file never blocks a new
run. Beside it, ``DIR/.nlgshimmy.lock.json`` names the holder (pid, host, start time, command)
so that a refused run can say who holds the folder.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

LOCK_FILE = ".nlgshimmy.lock"
HOLDER_FILE = ".nlgshimmy.lock.json"


class FolderBusy(RuntimeError):
    """Another run holds the output folder."""


class FolderLock:
    """``with FolderLock(folder):`` holds ``folder`` for this process or raises :class:`FolderBusy`
    at once (no waiting) naming the holder."""

    def __init__(self, folder: str | Path):
        from filelock import FileLock

        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.folder / LOCK_FILE), timeout=0)

    def __enter__(self) -> FolderLock:
        from filelock import Timeout

        try:
            self._lock.acquire()
        except Timeout:
            raise FolderBusy(f"{self.folder} is in use by another run ({self.holder()}); wait for it "
                             f"to finish, or use another --out folder") from None
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "command": " ".join(sys.argv)}
        tmp = self.folder / f".{HOLDER_FILE}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(info))
        os.replace(tmp, self.folder / HOLDER_FILE)
        return self

    def __exit__(self, *exc) -> None:
        (self.folder / HOLDER_FILE).unlink(missing_ok=True)
        self._lock.release()

    def holder(self) -> str:
        """'pid P on host H, started T' of the current holder (as far as it wrote it)."""
        try:
            info = json.loads((self.folder / HOLDER_FILE).read_text())
            return f"pid {info['pid']} on host {info['host']}, started {info['started']}: {info['command']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "holder unknown: it has not written its details yet"
