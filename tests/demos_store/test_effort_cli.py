"""``avstudio demos effort`` and the effort file of ``avstudio demos export`` (real store)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from demos_store import DemoStore
from demos_store.cli import demos_app
from demos_store.effort_versions import VersionInput, effort_report, set_version_source
from demos_store.effort_view import render
from tests.demos_store.effort_store import T0, build_history

runner = CliRunner()
VR, AV = {"mode": "vr", "fault": False}, {"mode": "av", "fault": True}


def two_versions(data_dir: Path) -> Sequence[VersionInput]:
    """What a studio data directory would say (the root CLI plugs in the studio's reader)."""
    assert (data_dir / "store.sqlite").is_file()
    return [
        VersionInput("v0001-rl", T0 + 5, selection=(VR,), success_rate=0.2, inference_episodes=50),
        VersionInput(
            "v0002-ref", T0 + 25, selection=(VR, AV), success_rate=0.5, inference_episodes=50
        ),
    ]


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return build_history(tmp_path / "data")


@pytest.fixture
def with_versions() -> Iterator[None]:
    previous = set_version_source(two_versions)
    yield
    set_version_source(previous)


def test_effort_json_without_versions(data: Path) -> None:
    result = runner.invoke(demos_app, ["effort", "--data", str(data), "--json"])
    assert result.exit_code == 0, result.output
    body = json.loads(result.output)
    assert [o["operator"] for o in body["operators"]] == ["bob", "cat", "ana"]
    assert body["versions"] == [] and body["totals"]["demos_recorded"] == 6


def test_effort_tables_with_versions(data: Path, with_versions: None) -> None:
    result = runner.invoke(demos_app, ["effort", "--data", str(data)])
    assert result.exit_code == 0, result.output
    assert "Human effort per operator (3)" in result.output
    assert "per policy version (2)" in result.output
    wide = Console(width=200, file=io.StringIO(), color_system=None)
    with DemoStore(data, read_only=True) as store:
        render(effort_report(store, two_versions(data)), wide, versions_known=True)
    text = wide.file.getvalue()
    assert "1 · 2 min 00 s" in text and "v0002-ref" in text and "+30.0 pp" in text
    assert "+720.0 pp/h" in text  # 0.3 per 150 s of human time
    one = runner.invoke(demos_app, ["effort", "--data", str(data), "--operator", "ana", "--json"])
    assert [o["operator"] for o in json.loads(one.output)["operators"]] == ["ana"]


def test_effort_errors_are_one_line(data: Path, tmp_path: Path) -> None:
    result = runner.invoke(demos_app, ["effort", "--data", str(data), "--operator", "zed"])
    assert result.exit_code == 2 and "no operator 'zed'" in result.output
    missing = runner.invoke(demos_app, ["effort", "--data", str(tmp_path / "none")])
    assert missing.exit_code == 2 and "cannot open the store" in missing.output


def test_export_writes_the_effort_beside_the_episodes(
    data: Path, tmp_path: Path, with_versions: None
) -> None:
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    out = tmp_path / "exported"
    result = runner.invoke(demos_app, ["export", str(out), "--data", str(data), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    effort = json.loads(Path(summary["effort_file"]).read_text())
    assert Path(summary["effort_file"]).parent == Path(summary["metadata_file"]).parent
    with DemoStore(data, read_only=True) as store:
        accepted = {r.id for r in store.list(status="accepted")}
        assert effort["store"] == store.uid
    assert {e["id"] for e in effort["episodes"]} == accepted  # the exported ones, with their cost
    assert {o["operator"] for o in effort["operators"]} == {"ana", "bob", "cat"}
    assert effort["versions"][1]["gain_per_human_hour"] == pytest.approx(7.2)
