"""Minari export round trip and the ``avstudio demos|faults`` commands with --json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from demos_store import DemoStore
from demos_store.cli import demos_app, faults_app
from demos_store.export import export_minari
from demos_store.synthetic import synthetic_episode

minari = pytest.importorskip("minari")
pytest.importorskip("h5py", reason="Minari writes HDF5 through h5py: install the minari extra")
runner = CliRunner()


@pytest.fixture
def data(tmp_path: Path) -> Path:
    path = tmp_path / "data"
    with DemoStore(path) as store:
        store.put_scene(b"snap", {}, scene_id="scene1")
        fault = store.faults.report(fault_id="f1", scene_id="scene1", required_demos=2)
        for i in range(3):
            ep = synthetic_episode(
                6 + i, seed=i, mode="av", fault_id=fault.id, label=(-1, 1, -10)[i]
            )
            store.put(ep, status="accepted" if i < 2 else "pending")
        store.put(synthetic_episode(4, seed=9, mode="vr", id="vr1"))
    return path


def test_minari_round_trip(data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with DemoStore(data) as store:
        ids = [r.id for r in store.list()]
        summary = export_minari(store, tmp_path / "out", ids=ids, dataset_id="studio/all-v0")
        originals = [store.get(i) for i in ids]
    assert summary["episodes"] == 4 and summary["steps"] == sum(e.n_steps for e in originals)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "out"))
    dataset = minari.load_dataset("studio/all-v0")
    for ours, theirs in zip(originals, dataset.iterate_episodes(), strict=True):
        for name in ("observations", "actions", "rewards", "terminations", "truncations"):
            assert getattr(theirs, name).dtype == getattr(ours, name).dtype
            np.testing.assert_array_equal(getattr(theirs, name), getattr(ours, name))
        np.testing.assert_array_equal(theirs.infos["label"][1:], ours.labels)
        np.testing.assert_array_equal(theirs.infos["mj_state"][1:], ours.mj_state)
        np.testing.assert_array_equal(theirs.infos["wall_time"][1:], ours.wall_time)
    side = json.loads(Path(summary["metadata_file"]).read_text())
    assert [r["id"] for r in side] == ids and side[0]["mode"] == "av"


def test_cli_export_defaults_to_accepted(data: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "exported"
    result = runner.invoke(demos_app, ["export", str(out), "--data", str(data), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["episodes"] == 2
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
    assert minari.load_dataset("avstudio/demos-v0").total_episodes == 2
    bad = runner.invoke(demos_app, ["export", str(out), "--format", "rlds", "--data", str(data)])
    assert bad.exit_code == 2 and "unknown export format" in bad.output


def test_cli_list_show_review(data: Path) -> None:
    def run(app, *args: str) -> object:
        result = runner.invoke(app, [*args, "--data", str(data), "--json"])
        assert result.exit_code == 0, result.output
        return json.loads(result.output)

    listed = run(demos_app, "list")
    assert len(listed) == 4 and {r["mode"] for r in listed} == {"av", "vr"}
    assert [r["id"] for r in run(demos_app, "list", "--mode", "vr")] == ["vr1"]
    shown = run(demos_app, "show", "vr1")
    assert shown["record"]["n_steps"] == 4 and shown["arrays"]["observations"]["shape"] == [5, 24]
    assert run(demos_app, "accept", "vr1", "--reviewer", "ann")["status"] == "accepted"
    assert run(demos_app, "reject", "vr1", "--reviewer", "ann", "--note", "shaky")["review_note"]
    assert run(faults_app, "list")[0]["status"] == "resolved"
    shown = run(faults_app, "show", "f1")
    assert shown["fault"]["demos_accepted"] == 2 and len(shown["demos"]) == 3
    assert run(demos_app, "check")["verify"]["missing"] == []
    human = runner.invoke(demos_app, ["list", "--data", str(data)])
    assert human.exit_code == 0 and "4 episodes" in human.output


def test_cli_errors_are_one_clear_line(data: Path) -> None:
    result = runner.invoke(demos_app, ["show", "nope", "--data", str(data), "--json"])
    assert result.exit_code == 2 and "no episode 'nope'" in json.loads(result.output)["error"]
    result = runner.invoke(faults_app, ["discard", "f1", "--reason", "x", "--data", str(data)])
    assert result.exit_code == 2 and "resolved" in result.output
    result = runner.invoke(demos_app, ["list", "--mode", "sim", "--data", str(data)])
    assert result.exit_code == 2 and "mode" in result.output
    missing = data.parent / "nowhere"
    result = runner.invoke(faults_app, ["list", "--data", str(missing), "--json"])
    assert result.exit_code == 2 and "no store at" in json.loads(result.output)["error"]
    assert not missing.exists()  # reading never creates a store


def test_cli_discard(tmp_path: Path) -> None:
    path = tmp_path / "d"
    with DemoStore(path) as store:
        store.faults.report(fault_id="f2")
    args = ["discard", "f2", "--reason", "duplicate of f1", "--data", str(path), "--json"]
    result = runner.invoke(faults_app, args)
    assert result.exit_code == 0 and json.loads(result.output)["status"] == "discarded"
