"""``avstudio demos effort`` through the root's plug: the studio's registry and inference stats."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from demos_store.effort_versions import knows_versions
from server.demos_cli import demos_app
from tests.demos_store.effort_store import build_history
from tests.server.effort_fixture import add_versions


def test_effort_reads_the_studio_versions(tmp_path: Path) -> None:
    data = build_history(tmp_path / "data")
    versions = add_versions(data)
    assert knows_versions()
    result = CliRunner().invoke(demos_app, ["effort", "--data", str(data), "--json"])
    assert result.exit_code == 0, result.output
    body = json.loads(result.output)
    assert [v["version"] for v in body["versions"]] == versions
    first, ref = body["versions"]
    assert (first["success_rate"], first["inference_episodes"]) == (0.2, 10)
    assert ref["demos_from"] == "selection replayed" and ref["demos"] == 3
    assert ref["gain_per_human_hour"] == pytest.approx(7.2)


def test_a_data_dir_without_policies_has_no_versions(tmp_path: Path) -> None:
    data = build_history(tmp_path / "data")
    result = CliRunner().invoke(demos_app, ["effort", "--data", str(data), "--json"])
    assert result.exit_code == 0 and json.loads(result.output)["versions"] == []
    assert not (data / "policies").exists() and not (data / "inference.sqlite").exists()
