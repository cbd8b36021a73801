"""Effort accounting over a real store: per demo, per operator, per policy version."""

from __future__ import annotations

from pathlib import Path

import pytest

from demos_store import DemoStore
from demos_store.effort import episode_efforts, operator_efforts
from demos_store.effort_versions import VersionInput, effort_report, selection_parts
from demos_store.episode import read_meta
from demos_store.errors import EpisodeFormatError, SelectionError
from tests.demos_store.effort_store import T0, build_history

VR = {"mode": "vr", "fault": False}
AV = {"mode": "av", "fault": True}


@pytest.fixture
def history(tmp_path: Path) -> DemoStore:
    path = build_history(tmp_path / "data")
    with DemoStore(path, read_only=True) as store:
        yield store


def test_each_demo_is_timed_by_the_best_clock_it_has(history: DemoStore) -> None:
    cost = {e.id: e for e in episode_efforts(history)}
    assert "roll-1" not in cost  # a policy rollout is nobody's effort
    assert (cost["ana-rec"].teleop_s, cost["ana-rec"].timing) == (30.0, "recording")
    assert (cost["ana-old"].teleop_s, cost["ana-old"].timing) == (pytest.approx(2.0), "wall_time")
    assert (cost["ana-one"].teleop_s, cost["ana-one"].timing) == (pytest.approx(0.1), "steps")
    assert cost["cat-takeover"].teleop_s == pytest.approx(10.0)  # 30 of 40 steps were the policy's
    # bob's 120 s claim covers his 30 s of driving; it is spread 2:1 over his two demos
    assert cost["bob-1"].human_s == pytest.approx(80.0)
    assert cost["bob-2"].human_s == pytest.approx(40.0)
    assert cost["ana-rec"].human_s == 30.0 and cost["bob-1"].fault_id == "f1"


def test_operators_count_demos_time_and_faults(history: DemoStore) -> None:
    rows = {r.operator: r for r in operator_efforts(history)}
    assert list(rows) == ["bob", "cat", "ana"]  # most human time first
    ana, bob, cat = rows["ana"], rows["bob"], rows["cat"]
    assert (ana.demos_recorded, ana.demos_accepted, ana.demos_rejected, ana.demos_pending) == (
        3, 1, 1, 1,
    )  # fmt: skip
    assert ana.human_s == pytest.approx(32.1) and ana.fault_claims == 0
    assert ana.timing == {"recording": 1, "wall_time": 1, "steps": 1}
    assert (bob.claim_s, bob.claim_to_accept_s, bob.faults_cleared) == (120.0, 120.0, 1)
    assert bob.teleop_s == 30.0 and bob.human_s == pytest.approx(120.0)
    assert bob.accepted_per_hour == pytest.approx(60.0)  # 2 accepted in 2 minutes
    # cat: a 50 s claim released without a clearance, then a takeover demo on the same fault
    assert (cat.claim_s, cat.claim_to_accept_s, cat.faults_cleared) == (50.0, 0.0, 0)
    assert cat.human_s == pytest.approx(50.0) and cat.demos_pending == 1


def test_success_gained_per_human_hour(history: DemoStore) -> None:
    versions = [
        VersionInput("v0001-rl", T0 + 5, selection=(VR,), success_rate=0.2, inference_episodes=50),
        VersionInput("v0002-noinf", T0 + 6, selection=(VR,)),  # never run: not a baseline
        VersionInput(
            "v0003-ref", T0 + 25, selection=(VR, AV), success_rate=0.5, inference_episodes=50
        ),
    ]
    report = effort_report(history, versions)
    first, untested, ref = report.versions
    assert (first.demos, first.human_s, first.demos_from) == (1, 30.0, "selection replayed")
    assert first.success_gain is None and first.baseline_version is None
    assert untested.baseline_version == "v0001-rl" and untested.success_gain is None
    assert ref.baseline_version == "v0001-rl" and ref.demos == 3
    assert ref.human_s == pytest.approx(150.0) and ref.new_human_s == pytest.approx(120.0)
    assert ref.operators == {"ana": pytest.approx(30.0), "bob": pytest.approx(120.0)}
    assert ref.success_gain == pytest.approx(0.3)
    assert ref.gain_per_human_hour == pytest.approx(0.3 / (150 / 3600))  # 7.2 per hour
    assert ref.gain_per_new_human_hour == pytest.approx(0.3 / (120 / 3600))
    totals = report.as_dict()["totals"]
    assert (totals["operators"], totals["demos_recorded"], totals["faults_cleared"]) == (3, 6, 1)


def test_a_replayed_selection_stops_at_the_version_and_recorded_ids_win(
    history: DemoStore,
) -> None:
    early = VersionInput("v0001-a", T0 + 1.5, selection=(VR, AV))  # before bob's demos
    recorded = VersionInput("v0002-b", T0 + 50, demo_ids=("bob-2", "gone"), selection=(VR,))
    a, b = effort_report(history, [early, recorded]).versions
    assert (a.demos, a.operators) == (1, {"ana": 30.0})
    assert (b.demos_from, b.demos, b.missing_demos) == ("recorded ids", 1, 1)
    assert b.human_s == pytest.approx(40.0)
    with pytest.raises(SelectionError, match="unknown keys"):
        selection_parts([{"mode": "vr", "episodes": 3}], until=T0)


def test_a_damaged_blob_is_timed_from_its_row(tmp_path: Path) -> None:
    path = build_history(tmp_path / "data")
    with DemoStore(path, durable=False) as store:
        blob = (
            store.episodes_dir
            / store._conn().execute("SELECT blob FROM episodes WHERE id = 'ana-rec'").fetchone()[0]
        )
        assert read_meta(blob)["extra"]["recording_s"] == 30.0
        blob.write_bytes(b"not an episode")
        with pytest.raises(EpisodeFormatError):
            read_meta(blob)
        cost = {e.id: e for e in episode_efforts(store)}
    assert cost["ana-rec"].timing == "wall_time"  # the row's first → last step span
    assert cost["ana-rec"].teleop_s == pytest.approx(0.45)
