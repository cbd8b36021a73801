"""What a method's demos need against a real store, in operator words (demo_requirements)."""

from __future__ import annotations

from pathlib import Path

import pytest

from demos_store import DemoStore
from demos_store.synthetic import synthetic_episode
from trainer.config import DemoSelection
from trainer.demo_requirements import check, selection_demos
from trainer.demos import DemosError, from_store

REF = [
    DemoSelection(mode="vr", status="accepted", fault=False, limit=100),
    DemoSelection(mode="av", status="accepted", fault=True, limit=250),
]


@pytest.fixture
def one_vr(tmp_path: Path) -> Path:
    """A fresh studio's store after one accepted VR demo (and a pending one that never counts)."""
    with DemoStore(tmp_path / "store") as store:
        store.put(synthetic_episode(5, seed=0, mode="vr", created_at=1.0), status="accepted")
        store.put(synthetic_episode(5, seed=1, mode="vr", created_at=2.0))
    return tmp_path / "store"


def test_ref_on_one_demo_says_what_is_missing_and_the_way_out(one_vr: Path) -> None:
    with DemoStore(one_vr) as store:
        needs = check(store, REF, method="ref")
    assert not needs.ready and needs.total == 1
    assert [(p.have, p.missing) for p in needs.parts] == [(1, 99), (0, 250)]
    assert needs.message == (
        "REF needs 100 accepted random-scene VR demos (you have 1: record 99 more); "
        "250 accepted AV fault-clearance demos (you have 0: record 250 more). "
        "Or train on what there is (1 demo)."
    )
    assert "strict" not in needs.message


def test_take_what_there_is_and_the_presets(one_vr: Path) -> None:
    parts, strict = selection_demos("available", REF)
    assert not strict and [p["limit"] for p in parts] == [100, 250]
    with DemoStore(one_vr) as store:
        there = check(store, [DemoSelection(**p) for p in parts], strict=strict, method="ref")
        assert there.ready
        assert there.message == (
            "REF trains on what there is: 1 of 100 accepted random-scene VR demos and 0 of 250 "
            "accepted AV fault-clearance demos (1 demo in all)."
        )
        faults, strict = selection_demos("faults", REF)
        none = check(store, [DemoSelection(**p) for p in faults], strict=strict, method="rl_il")
    assert not none.ready and none.message.startswith("RL-IL needs at least one demo")
    with pytest.raises(DemosError, match="unknown demo selection 'some'"):
        selection_demos("some", REF)


def test_the_trainer_refuses_in_the_same_words(one_vr: Path) -> None:
    with pytest.raises(DemosError) as refused:
        from_store(one_vr, REF, method="ref")
    assert str(refused.value).startswith("REF needs 100 accepted random-scene VR demos")
    arrays = from_store(one_vr, REF, strict=False, method="ref")  # what there is: the one demo
    assert len(arrays.episode_ids) == 1 and len(arrays) == 5


def test_no_demos_needed_and_a_full_selection(one_vr: Path) -> None:
    with DemoStore(one_vr) as store:
        rl = check(store, [], method="rl", uses_demos=False)
        full = check(store, [DemoSelection(mode="vr", limit=1)], method="rl_il")
    assert rl.ready and rl.message == "RL needs no demos: it learns from the twin's reward alone."
    assert (
        full.ready
        and full.message == "RL-IL trains on 1 accepted VR demos: the store has them all."
    )
    assert full.view()["parts"][0] == {
        "mode": "vr",
        "status": "accepted",
        "fault": None,
        "limit": 1,
        "have": 1,
        "missing": 0,
        "label": "accepted VR demos",
    }
