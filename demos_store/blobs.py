"""Crash-safe blob files (written by :func:`demos_store.atomic.write_atomic`) and their recovery.

A blob file is named ``{id}.{tag}{suffix}`` with a tag unique to the write (a random token
for episodes, the content hash for scenes), so two writers of one id never overwrite each
other's file: the database row decides which file is real. Temp files carry the
writer's pid (``.{id}.{pid}.{rand}.tmp``) so recovery can tell a dead writer's leftovers from a
live writer's work in progress.
"""

from __future__ import annotations

import fcntl
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from demos_store.atomic import TMP_SUFFIX


def blob_name(item_id: str, tag: str, suffix: str) -> str:
    """Final file name of a blob."""
    return f"{item_id}.{tag}{suffix}"


def read_file(path: Path) -> bytes:
    """Read a whole blob."""
    with open(path, "rb") as f:
        return f.read()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale_tmp_files(directory: Path, *, exclusive: bool, max_age_s: float = 3600.0) -> list[Path]:
    """Temp files no live writer will rename: all of them when we hold the store exclusively."""
    found = []
    now = time.time()
    for path in directory.glob(f".*{TMP_SUFFIX}"):
        parts = path.name.rsplit(".", 3)
        pid = int(parts[1]) if len(parts) == 4 and parts[1].isdigit() else -1
        try:
            old = now - path.stat().st_mtime > max_age_s
        except FileNotFoundError:
            continue
        if exclusive or pid < 0 or old or not _pid_alive(pid):
            found.append(path)
    return found


@dataclass
class RecoveryReport:
    """What opening the store found and did; empty lists mean a clean store."""

    removed_tmp: list[str] = field(default_factory=list)
    quarantined: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    corrupt: list[str] = field(default_factory=list)
    exclusive: bool = False

    @property
    def clean(self) -> bool:
        return not (self.removed_tmp or self.quarantined or self.missing or self.corrupt)

    def as_dict(self) -> dict[str, object]:
        return {
            "removed_tmp": self.removed_tmp,
            "quarantined": self.quarantined,
            "missing": self.missing,
            "corrupt": self.corrupt,
            "exclusive": self.exclusive,
        }


class DirLock:
    """An flock on ``.lock``: exclusive while recovering alone, shared while the store is open.

    Recovery may quarantine unreferenced blobs only when no other process has the store open,
    because another writer may have renamed a blob and not yet committed its row.
    """

    def __init__(self, path: Path, *, read_only: bool = False) -> None:
        if not read_only:
            self._fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
            return
        try:  # a reader takes the shared lock where it can, and goes without where it cannot
            self._fd = os.open(path, os.O_RDONLY)
        except OSError:
            self._fd = -1

    def try_exclusive(self) -> bool:
        if self._fd < 0:
            return False
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        return True

    def shared(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_SH)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
