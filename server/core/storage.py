"""A write the data directory refused, as an answer a person can act on (507 or 503).

The store writes blob files and SQLite rows; a full disk, a read-only mount or an I/O error
surfaces as `OSError` or `sqlite3.OperationalError`. `storage_error(exc, doing)` turns one into
`StorageUnavailable`: HTTP 507 when space ran out (ENOSPC, EDQUOT, EFBIG, SQLite's "database or
disk is full"), 503 otherwise (read-only, not writable, I/O error, database busy), with one line
saying what failed, why and what to do. `storing(doing)` wraps a block;
`server.web.storage_errors.install(app)` maps any such exception that reaches FastAPI the same
way, so no storage failure answers 500.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sqlite3
import tempfile
from collections.abc import Iterator
from pathlib import Path

from server.core.errors import StudioError

FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
READ_ONLY = (errno.EROFS, errno.EACCES, errno.EPERM)
STORAGE_ERRNOS = (*FULL, *READ_ONLY, errno.EIO, errno.ENOTDIR, errno.EISDIR)


class StorageUnavailable(StudioError):
    """The data directory could not take a write; `status_code` is 507 (full) or 503."""

    def __init__(self, message: str, status_code: int) -> None:
        super().__init__(message)
        self.status_code = status_code


def _reason(exc: BaseException) -> tuple[int, str]:
    if isinstance(exc, sqlite3.Error):
        text = str(exc)
        if "full" in text:
            return 507, "the disk is full (database or disk is full)"
        if "readonly" in text or "read-only" in text:
            return 503, "the data directory is read-only (attempt to write a readonly database)"
        if "locked" in text or "busy" in text:
            return 503, f"the database is busy ({text}); try again"
        return 503, f"the database could not be written ({text})"
    code = getattr(exc, "errno", None)
    why = getattr(exc, "strerror", None) or str(exc)
    if code in FULL:
        return 507, f"the disk is full ({why})"
    if code in READ_ONLY:
        return 503, f"the data directory is not writable ({why})"
    return 503, f"the data directory failed a write ({why})"


def storage_error(exc: BaseException, doing: str, keep: str = "") -> StorageUnavailable:
    """`exc` (OSError / sqlite3 error) as a one-line StorageUnavailable about `doing`."""
    status, why = _reason(exc)
    fix = "free some space" if status == 507 else "make the data directory writable"
    tail = f"; {keep}" if keep else ""
    return StorageUnavailable(f"could not {doing}: {why}; {fix} and try again{tail}", status)


@contextlib.contextmanager
def storing(doing: str, keep: str = "") -> Iterator[None]:
    """Raise StorageUnavailable for a storage failure inside the block."""
    try:
        yield
    except (OSError, sqlite3.OperationalError) as exc:  # the block writes the store: all are
        raise storage_error(exc, doing, keep) from exc


def is_storage_failure(exc: BaseException) -> bool:
    """A refused write of the disk or the database (not a network OSError, not a bug)."""
    if isinstance(exc, sqlite3.OperationalError):
        return True
    return isinstance(exc, OSError) and getattr(exc, "errno", None) in STORAGE_ERRNOS


def unwritable_reason(data_dir: Path) -> str | None:
    """Why the studio cannot write `data_dir` (created if missing), or None: a probe file is
    created and removed, so a read-only mount or a full disk shows before anything starts."""
    try:
        data_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=data_dir)
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
