"""Files that survive a crash: the one atomic, durable write of the project.

A file written with :func:`write_atomic` appears under its name only with all its bytes, and
once the call returns it is on disk (the file and the directory entry fsynced): a crash or
power loss leaves either the old file or the new one, never a torn or empty one. A folder
written with :func:`write_folder` appears whole or not at all, the same way.

It lives in demos_store because every package that must not lose a file may import
demos_store (trainer: policies, metrics, Ray run files; server: jobs, seeding markers;
demos_store itself: blobs, credentials), and it needs the standard library only. twin imports
nothing of ours; its only file writer is the fill cache, a cache whose reader checks every
file and remakes a torn one (``twin.fill``), so it needs the rename, not the durability.

Temp names are ``.{name}.{pid}.{random}.tmp`` beside the target: recovery
(``demos_store.blobs.stale_tmp_files``) tells a dead writer's leftovers by that pid.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path

TMP_SUFFIX = ".tmp"
PRIVATE = 0o600  # owner only: the default (episodes, credentials, job records)
SHARED = 0o666  # what open() would use: the umask decides (files other users read)


def fsync_dir(directory: str | Path) -> None:
    """Make a rename (or a new entry) in ``directory`` durable."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def tmp_path(final: Path) -> Path:
    """A fresh temp name beside ``final`` carrying this writer's pid."""
    return final.with_name(f".{final.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def write_atomic(
    path: str | Path, data: bytes | str, *, durable: bool = True, mode: int = PRIVATE
) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` so that the name appears only with all of it.

    ``durable=False`` skips the fsyncs (tests and scratch stores only: then a power loss may
    lose the write, though a crash of the process still cannot tear it).
    """
    final = Path(path)
    blob = data.encode() if isinstance(data, str) else data
    tmp = tmp_path(final)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        view = memoryview(blob)
        while view:
            view = view[os.write(fd, view) :]
        if durable:
            os.fsync(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    os.close(fd)
    try:
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if durable:
        fsync_dir(final.parent)
    return final


def replace_durable(src: str | Path, dst: str | Path) -> None:
    """``os.replace(src, dst)`` and make it durable (both directories fsynced)."""
    src, dst = Path(src), Path(dst)
    os.replace(src, dst)
    fsync_dir(dst.parent)
    if src.parent.resolve() != dst.parent.resolve():
        fsync_dir(src.parent)


def write_folder(path: str | Path, files: dict[str, bytes], *, mode: int = PRIVATE) -> Path:
    """Create the folder ``path`` holding ``files`` (name -> bytes), whole or not at all.

    The files are written and fsynced in a temp folder (owner only, as ``tempfile.mkdtemp``)
    beside it, which is then renamed into place; an existing non-empty ``path`` fails the
    rename (OSError) and is left as it was.
    """
    final = Path(path)
    tmp = tmp_path(final)
    tmp.mkdir(mode=0o700)
    try:
        for name, data in files.items():
            write_atomic(tmp / name, data, mode=mode)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    fsync_dir(final.parent)
    return final
