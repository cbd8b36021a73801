"""A store on read-only media opens read-only (issue 17, item 5).

The store lives on a tmpfs of the test's own, remounted read-only once the store is closed (a
real EROFS for every write, root included): `avstudio demos list/show/check/export` read it,
nothing is written, and `avstudio serve` on it prints one line and exits 2.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from demos_store import DemoStore
from demos_store.cli import demos_app
from demos_store.errors import ReadOnlyStoreError
from demos_store.synthetic import synthetic_episode
from tests.polling import scaled

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _mount(*args: str) -> bool:
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@pytest.fixture
def backup(tmp_path: Path) -> Iterator[Path]:
    """A store of 3 episodes (2 accepted) on a tmpfs that is then remounted read-only."""
    mnt = tmp_path / "media"
    mnt.mkdir()
    if not _mount("-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mnt)):
        pytest.skip("mounting a tmpfs needs root")
    with DemoStore(mnt / "data") as store:
        for i in range(3):
            store.put(synthetic_episode(5, seed=i, id=f"e{i}"))
        store.accept("e0", reviewer="ann")
        store.accept("e1", reviewer="ann")
    assert not (mnt / "data" / "store.sqlite-shm").exists()  # SQLite cleaned up on close
    assert _mount("-o", "remount,ro", str(mnt))
    yield mnt / "data"
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_read_only_store_reads_and_refuses_writes(backup: Path) -> None:
    with pytest.raises(OSError):  # what `avstudio demos list` used to do
        DemoStore(backup)
    with DemoStore(backup, read_only=True) as store:
        assert store.count() == 3 and store.count(status="accepted") == 2
        assert store.get("e0").n_steps == 5 and store.recovery.missing == []
        with pytest.raises(ReadOnlyStoreError, match="open read-only"):
            store.put(synthetic_episode(5, seed=7))
        with pytest.raises(ReadOnlyStoreError):
            store.accept("e2", reviewer="ann")
        assert store.verify().corrupt == []


def test_the_reading_commands_work_on_a_read_only_store(backup: Path, tmp_path: Path) -> None:
    listed = runner.invoke(demos_app, ["list", "--data", str(backup), "--json"])
    assert listed.exit_code == 0, listed.output
    assert sorted(r["id"] for r in json.loads(listed.output)) == ["e0", "e1", "e2"]
    shown = runner.invoke(demos_app, ["show", "e1", "--data", str(backup), "--json"])
    assert shown.exit_code == 0 and json.loads(shown.output)["record"]["status"] == "accepted"
    checked = runner.invoke(demos_app, ["check", "--data", str(backup), "--json"])
    assert checked.exit_code == 0, checked.output
    assert json.loads(checked.output)["read_only"] is True
    pytest.importorskip("minari")
    out = tmp_path / "exported"
    exported = runner.invoke(demos_app, ["export", str(out), "--data", str(backup), "--json"])
    assert exported.exit_code == 0, exported.output
    assert json.loads(exported.output)["episodes"] == 2
    refused = runner.invoke(demos_app, ["accept", "e2", "--reviewer", "ann", "--data", str(backup)])
    assert refused.exit_code == 1 and "Traceback" not in refused.output


def test_serve_on_a_read_only_data_dir_says_so_in_one_line_and_exits_2(backup: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--data-dir", str(backup)],
        capture_output=True, text=True, cwd=REPO, timeout=scaled(120),
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "not writable (Read-only file system)" in lines[0], lines


def test_a_read_only_reader_sees_a_live_writer(tmp_path: Path) -> None:
    """Read-only is not a snapshot: a reader beside a running studio sees its new demos."""
    with DemoStore(tmp_path / "data") as writer:
        writer.put(synthetic_episode(4, seed=1, id="a"))
        with DemoStore(tmp_path / "data", read_only=True) as reader:
            assert reader.count() == 1
            writer.put(synthetic_episode(4, seed=2, id="b"))
            assert reader.count() == 2
