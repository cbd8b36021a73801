"""The house CLI convention (demos_store.cli_exit): bad input exits 2, failed work exits 1,
each with one line on stderr."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from demos_store import DemoStore
from demos_store.cli import demos_app
from demos_store.cli_exit import RUNTIME, USAGE, fail
from demos_store.synthetic import synthetic_episode

runner = CliRunner()


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_fail_prints_one_plain_line_on_stderr_and_exits_with_the_code(capsys) -> None:
    with pytest.raises(typer.Exit) as raised:
        fail("shape [3, 4] is wrong", RUNTIME)
    assert raised.value.exit_code == RUNTIME
    out = capsys.readouterr()
    assert out.out == "" and _lines(out.err) == ["error: shape [3, 4] is wrong"]
    with pytest.raises(typer.Exit) as raised:
        fail("no such id", as_json=True)
    assert raised.value.exit_code == USAGE
    assert json.loads(capsys.readouterr().out) == {"error": "no such id"}


@pytest.fixture
def data(tmp_path: Path) -> Path:
    with DemoStore(tmp_path / "data") as store:
        store.put(synthetic_episode(6, seed=0, id="e0"))
    return tmp_path / "data"


def test_a_bad_input_exits_2_with_one_line_on_stderr(data: Path) -> None:
    result = runner.invoke(demos_app, ["show", "nope", "--data", str(data)])
    assert result.exit_code == USAGE == 2
    assert result.stdout == "" and len(_lines(result.stderr)) == 1
    assert _lines(result.stderr)[0].startswith("error: ") and "nope" in result.stderr


def test_a_runtime_failure_exits_1_with_one_line_on_stderr(data: Path) -> None:
    with DemoStore(data) as store:
        (name,) = store._conn().execute("SELECT blob FROM episodes").fetchone()
        blob = store.episodes_dir / name
    blob.write_bytes(blob.read_bytes()[:-5])  # damage found on reading: not the user's input
    result = runner.invoke(demos_app, ["show", "e0", "--data", str(data)])
    assert result.exit_code == RUNTIME == 1, result.output
    assert result.stdout == "" and len(_lines(result.stderr)) == 1, result.stderr
