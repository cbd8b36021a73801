"""The fault queue: report, claim (atomic across processes), lease expiry, resolve, discard."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from demos_store import ClaimError, DemoStore, InvalidTransitionError, NotFoundError
from demos_store.synthetic import synthetic_episode
from tests.clock import Clock


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def fstore(tmp_path: Path, clock: Clock):
    with DemoStore(tmp_path / "data", clock=clock) as s:
        yield s


def _demo(fault_id: str, seed: int, **kw) -> object:
    return synthetic_episode(8, seed=seed, mode="av", fault_id=fault_id, **kw)


def test_report_checks_references(fstore: DemoStore) -> None:
    rollout = synthetic_episode(8, seed=99, mode="rollout", label=0)
    fstore.put(rollout)
    scene = fstore.put_scene(b"snapshot", {"parts": 12})
    fault = fstore.faults.report(
        scene_id=scene, policy_version="ppo-3", rollout_episode_id=rollout.id
    )
    assert (fault.status, fault.required_demos, fault.demos_attached) == ("open", 10, 0)
    with pytest.raises(NotFoundError, match="scene"):
        fstore.faults.report(scene_id="nope")
    with pytest.raises(NotFoundError, match="episode"):
        fstore.faults.report(rollout_episode_id="nope")
    with pytest.raises(ValueError, match="at least 1"):
        fstore.faults.report(required_demos=0)
    with pytest.raises(InvalidTransitionError, match="already"):
        fstore.faults.report(fault_id=fault.id)


def test_claim_release_and_lease_expiry(fstore: DemoStore, clock: Clock) -> None:
    fault = fstore.faults.report()
    claim = fstore.faults.claim(fault.id, "ann", lease_s=60)
    assert fstore.faults.get(fault.id).claimed_by == "ann"
    with pytest.raises(ClaimError, match="claimed by ann"):
        fstore.faults.claim(fault.id, "bob")
    clock.now += 30
    fstore.faults.renew(claim.token, lease_s=60)
    clock.now += 59
    assert fstore.faults.get(fault.id).status == "claimed"
    clock.now += 2  # ann vanished: the lease ran out
    assert fstore.faults.get(fault.id).status == "open"
    with pytest.raises(ClaimError, match="no longer held"):
        fstore.faults.renew(claim.token)
    bob = fstore.faults.claim(fault.id, "bob")
    assert fstore.faults.release(bob.token).status == "open"
    with pytest.raises(ClaimError):
        fstore.faults.release(bob.token)


def test_claim_next_takes_the_oldest(fstore: DemoStore, clock: Clock) -> None:
    first = fstore.faults.report()
    clock.now += 1
    second = fstore.faults.report()
    assert fstore.faults.claim_next("ann").fault_id == first.id
    assert fstore.faults.claim_next("bob").fault_id == second.id
    assert fstore.faults.claim_next("cat") is None
    assert [f.id for f in fstore.faults.list("claimed")] == [first.id, second.id]
    assert [f.id for f in fstore.faults.list(newest_first=True)] == [second.id, first.id]


def test_resolves_when_enough_demos_are_accepted(fstore: DemoStore, clock: Clock) -> None:
    fault = fstore.faults.report(required_demos=2)
    claim = fstore.faults.claim(fault.id, "ann", lease_s=600)
    demos = [_demo(fault.id, seed=i) for i in range(3)]
    for demo in demos:  # demos name their fault: attached on put
        fstore.put(demo)
    clock.now += 120
    fstore.accept(demos[0].id, reviewer="r")
    fstore.reject(demos[1].id, reviewer="r")
    assert fstore.faults.get(fault.id).status == "claimed"
    fstore.accept(demos[2].id, reviewer="r")
    resolved = fstore.faults.get(fault.id)
    assert (resolved.status, resolved.demos_attached, resolved.demos_accepted) == ("resolved", 3, 2)
    with pytest.raises(ClaimError):
        fstore.faults.renew(claim.token)
    with pytest.raises(InvalidTransitionError, match="resolved"):
        fstore.faults.discard(fault.id, "too late")
    effort = fstore.faults.effort(fault.id)
    assert effort["claim_seconds"] == pytest.approx(120.0)
    assert effort["demos_accepted"] == 2 and effort["demos_attached"] == 3
    assert effort["accepted_per_hour"] == pytest.approx(60.0)
    assert effort["demo_seconds"] == pytest.approx(3 * 7 * 0.05)
    assert effort["operator_seconds"] == {"ann": pytest.approx(120.0)}


def test_explicit_attach_and_late_report(fstore: DemoStore) -> None:
    early = _demo("f-late", seed=1)
    fstore.put(early, status="accepted")  # recorded before the fault reached this store
    fault = fstore.faults.report(fault_id="f-late", required_demos=2)
    assert fault.demos_attached == 1 and fault.demos_accepted == 1
    loose = synthetic_episode(8, seed=2, mode="av")
    fstore.put(loose, status="accepted")
    assert fstore.faults.attach(fault.id, loose.id).status == "resolved"
    assert {r.id for r in fstore.list(fault_id=fault.id)} == {early.id, loose.id}
    with pytest.raises(NotFoundError):
        fstore.faults.attach(fault.id, "nope")


def test_rollouts_are_not_counted_as_demos(fstore: DemoStore) -> None:
    fault = fstore.faults.report(required_demos=1)
    fstore.put(synthetic_episode(8, mode="rollout", fault_id=fault.id, label=0), status="accepted")
    assert fstore.faults.get(fault.id).demos_attached == 0


def test_discard_needs_a_reason(fstore: DemoStore) -> None:
    fault = fstore.faults.report()
    claim = fstore.faults.claim(fault.id, "ann")
    with pytest.raises(InvalidTransitionError, match="reason"):
        fstore.faults.discard(fault.id, " ")
    discarded = fstore.faults.discard(fault.id, "part fell out of the bin")
    assert (discarded.status, discarded.discard_reason) == ("discarded", "part fell out of the bin")
    with pytest.raises(ClaimError):
        fstore.faults.renew(claim.token)
    with pytest.raises(InvalidTransitionError):
        fstore.faults.claim(fault.id, "bob")
    with pytest.raises(InvalidTransitionError, match="discarded"):
        fstore.faults.attach(fault.id, "x")
    assert fstore.faults.effort(fault.id)["claims"] == 1


def test_two_processes_claim_the_same_faults(tmp_path: Path, workers) -> None:
    data = tmp_path / "data"
    with DemoStore(data) as store:
        faults = [store.faults.report().id for _ in range(20)]
    racers = [workers("claimer", str(data), name) for name in ("ann", "bob", "cat")]
    for racer in racers:
        assert racer.read()["ready"]
    t0 = time.time() + 0.2
    starts = [t0 + 0.02 * k for k in range(len(faults))]  # one simultaneous race per fault
    for racer in racers:
        racer.send({"faults": faults, "at": starts})
    results = [racer.read() for racer in racers]
    won = [fault for result in results for fault in result["won"]]
    print("wins per process:", [len(r["won"]) for r in results])
    assert sorted(won) == sorted(faults)  # every fault won exactly once
    with DemoStore(data) as store:
        owners = {f.id: f.claimed_by for f in store.faults.list("claimed")}
    for racer, result, name in zip(racers, results, ("ann", "bob", "cat"), strict=True):
        assert all(owners[f] == name for f in result["won"])
        racer.stop()


def test_expired_lease_of_a_killed_process_frees_the_fault(tmp_path: Path, workers) -> None:
    data = tmp_path / "data"
    with DemoStore(data) as store:
        fault = store.faults.report().id
    ann = workers("claimer", str(data), "ann")
    assert ann.read()["ready"]
    ann.send({"faults": [fault], "lease": 60})
    assert ann.read()["won"] == [fault]
    ann.kill()  # the operator's browser and server process vanish
    bob = workers("claimer", str(data), "bob")
    assert bob.read()["ready"]
    bob.send({"faults": [fault]})
    assert bob.read()["won"] == []  # still leased
    bob.send({"faults": [fault], "skew": 61})  # a minute later on bob's clock: ann's lease ran out
    assert bob.read()["won"] == [fault]
