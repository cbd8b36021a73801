"""Training arrays from a selection: the paper's '100 VR + 250 AV fault demos', in miniature."""

from __future__ import annotations

import numpy as np
import pytest

from demos_store import DemoStore, Part, SelectionError, build_dataset
from demos_store.datasets import parse_selection
from demos_store.synthetic import synthetic_episode


@pytest.fixture
def filled(store: DemoStore) -> DemoStore:
    fault = store.faults.report(fault_id="f1", required_demos=100)
    for i in range(6):
        store.put(
            synthetic_episode(5 + i, seed=i, mode="vr", created_at=100.0 + i), status="accepted"
        )
    for i in range(4):
        ep = synthetic_episode(
            7, seed=10 + i, mode="av", fault_id=fault.id, created_at=200.0 + i, label=1
        )
        store.put(ep, status="accepted")
    store.put(synthetic_episode(9, seed=20, mode="vr", created_at=50.0))  # pending: never picked
    store.put(synthetic_episode(9, seed=21, mode="av", created_at=60.0), status="rejected")
    return store


def test_ref_style_selection(filled: DemoStore) -> None:
    data = build_dataset(filled, [Part.of(2, mode="vr"), Part.of(3, mode="av", has_fault=True)])
    vr = [r.id for r in filled.list(mode="vr", status="accepted")][:2]
    av = [r.id for r in filled.list(mode="av", has_fault=True)][:3]
    assert data.episode_ids == vr + av
    assert len(data) == 5 + 6 + 3 * 7
    assert [p["taken"] for p in data.parts] == [2, 3]
    first = filled.get(vr[0])
    np.testing.assert_array_equal(data.obs[:5], first.observations[:-1])
    np.testing.assert_array_equal(data.next_obs[:5], first.observations[1:])
    np.testing.assert_array_equal(data.actions[:5], first.actions)
    assert data.dones[4] and not data.dones[:4].any()  # terminations only
    assert data.obs.dtype == np.float32 and data.labels.dtype == np.int8
    assert data.weights.dtype == np.float32 and (data.weights == 1).all()
    assert data.episode_index[:5].tolist() == [0] * 5 and data.episode_index[-1] == 4


def test_truncations_are_not_dones(store: DemoStore) -> None:
    store.put(synthetic_episode(4, terminated=False), status="accepted")
    data = build_dataset(store, [Part.of()])
    assert not data.dones.any() and data.truncations[-1]


def test_label_weights(filled: DemoStore) -> None:
    data = build_dataset(filled, [Part.of(1, mode="vr"), Part.of(1, mode="av")],
                         label_weights={"intervention": 2.0, -1: 0.5})  # fmt: skip
    assert set(data.weights[data.labels == 1].tolist()) == {2.0}
    assert set(data.weights[data.labels == -1].tolist()) == {0.5}
    with pytest.raises(SelectionError, match="not a label"):
        build_dataset(filled, [Part.of(1)], label_weights={5: 1.0})


def test_deterministic_and_disjoint(filled: DemoStore) -> None:
    parts = [Part.of(3), Part.of(None, mode="vr")]
    a, b = build_dataset(filled, parts), build_dataset(filled, parts)
    assert a.episode_ids == b.episode_ids and np.array_equal(a.obs, b.obs)
    assert len(set(a.episode_ids)) == len(a.episode_ids) == 6  # the 3 oldest are vr: no repeats
    assert [p["taken"] for p in a.parts] == [3, 3]


def test_not_enough_episodes(filled: DemoStore) -> None:
    with pytest.raises(SelectionError, match="asks for 50 episodes, the store has 6"):
        build_dataset(filled, [Part.of(50, mode="vr")])
    data = build_dataset(filled, [Part.of(50, mode="vr")], strict=False)
    assert data.parts[0]["taken"] == 6


def test_all_statuses_on_request(filled: DemoStore) -> None:
    assert len(build_dataset(filled, [Part.of(None, status=None)]).episode_ids) == 12


def test_mixed_dimensions_are_refused(store: DemoStore) -> None:
    store.put(synthetic_episode(3, obs_dim=4, seed=1), status="accepted")
    store.put(synthetic_episode(3, obs_dim=5, seed=2), status="accepted")
    with pytest.raises(SelectionError, match="mix"):
        build_dataset(store, [Part.of()])


def test_empty_selection_gives_empty_arrays(store: DemoStore) -> None:
    data = build_dataset(store, [Part.of(None)])
    assert len(data) == 0 and data.episode_ids == []


def test_parse_selection() -> None:
    parts = parse_selection("100:mode=vr; 250:mode=av,has_fault=true; *:status=any")
    assert [p.limit for p in parts] == [100, 250, None]
    assert parts[0].filter.status == "accepted" and parts[1].filter.has_fault is True
    assert parts[2].filter.status is None
    for bad in ("", "x:mode=vr", "5:mode", "5:colour=red", "5:mode=sim"):
        with pytest.raises((SelectionError, ValueError)):
            parse_selection(bad)
