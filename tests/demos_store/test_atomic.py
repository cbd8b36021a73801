"""The one atomic write: a name appears only with all its bytes, a killed writer tears nothing."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from demos_store.atomic import replace_durable, write_atomic, write_folder
from tests.polling import scaled

WRITER = """
import sys
from demos_store.atomic import write_atomic
path, n = sys.argv[1], 0
while True:  # alternate two complete contents as fast as it can, until killed
    write_atomic(path, (b"a" if n % 2 else b"b") * 2_000_000)
    n += 1
    if n == 3:
        print("writing", flush=True)
"""


def test_bytes_and_text_land_whole_owner_only_without_leftovers(tmp_path: Path) -> None:
    path = write_atomic(tmp_path / "x.json", '{"v": 1}')
    assert path.read_text() == '{"v": 1}'
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    write_atomic(path, b"\x00" * 10, durable=False)
    assert path.read_bytes() == b"\x00" * 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "inside").write_text("busy")  # a non-empty folder: replace fails
    with pytest.raises(OSError):
        write_atomic(tmp_path / "taken", b"new")
    assert (tmp_path / "taken" / "inside").read_text() == "busy"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_a_killed_writer_leaves_one_whole_version(tmp_path: Path) -> None:
    target = tmp_path / "big.bin"
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(target)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=repo,
        env={**os.environ, "PYTHONPATH": str(repo)},
    )
    try:
        assert proc.stdout.readline().strip() == "writing"
        for _ in range(20):  # every read while it writes sees one whole version
            data = target.read_bytes()
            assert len(data) == 2_000_000 and data in (b"a" * 2_000_000, b"b" * 2_000_000)
    finally:
        proc.kill()
        proc.wait(timeout=scaled(30))
    data = target.read_bytes()
    assert data in (b"a" * 2_000_000, b"b" * 2_000_000)


def test_a_folder_appears_whole_or_not_at_all(tmp_path: Path) -> None:
    made = write_folder(tmp_path / "v1", {"a.txt": b"A", "b.txt": b"B"})
    assert sorted(p.name for p in made.iterdir()) == ["a.txt", "b.txt"]
    with pytest.raises(OSError):  # the name is taken: nothing changes, no temp folder stays
        write_folder(tmp_path / "v1", {"c.txt": b"C"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v1"]
    assert (made / "a.txt").read_bytes() == b"A"


def test_replace_durable_moves_across_folders(tmp_path: Path) -> None:
    (tmp_path / "staging").mkdir()
    write_atomic(tmp_path / "staging" / "f", b"1")
    replace_durable(tmp_path / "staging" / "f", tmp_path / "f")
    assert (tmp_path / "f").read_bytes() == b"1"
    assert not list((tmp_path / "staging").iterdir())
