"""Team safety in the store: a claimed fault is its holder's; the take-over is explicit."""

from __future__ import annotations

from pathlib import Path

import pytest

from demos_store import ClaimError, DemoStore, InvalidTransitionError
from demos_store.synthetic import synthetic_episode


@pytest.fixture
def fstore(tmp_path: Path):
    with DemoStore(tmp_path / "data") as s:
        yield s


def test_discard_of_a_held_fault_needs_its_holder(fstore: DemoStore) -> None:
    fault = fstore.faults.report()
    claim = fstore.faults.claim(fault.id, "ana")
    with pytest.raises(ClaimError, match=f"fault {fault.id} is claimed by ana: only ana"):
        fstore.faults.discard(fault.id, "glare", by="bob")
    with pytest.raises(ClaimError, match="takeover"):
        fstore.faults.discard(fault.id, "glare", by="", token="not-the-token")
    assert fstore.faults.get(fault.id).status == "claimed"
    assert fstore.faults.discard(fault.id, "glare", by="", token=claim.token).status == "discarded"


def test_the_holder_by_name_and_an_open_fault_discard(fstore: DemoStore) -> None:
    held, free = fstore.faults.report(), fstore.faults.report()
    fstore.faults.claim(held.id, "ana")
    assert fstore.faults.discard(held.id, "sensor glitch", by="ana").status == "discarded"
    assert fstore.faults.discard(free.id, "part missing", by="bob").status == "discarded"


def test_take_over_ends_the_old_claim_and_says_who(fstore: DemoStore) -> None:
    fault = fstore.faults.report()
    ana = fstore.faults.claim(fault.id, "ana")
    assert fstore.faults.taken_over_by(ana.token) is None
    bob = fstore.faults.take_over(fault.id, "bob")
    assert (bob.operator, bob.taken_from) == ("bob", "ana")
    assert fstore.faults.get(fault.id).claimed_by == "bob"
    assert fstore.faults.taken_over_by(ana.token) == "bob"
    assert fstore.faults.taken_over_by(bob.token) is None
    with pytest.raises(ClaimError):
        fstore.faults.renew(ana.token)  # the old token holds nothing now
    fstore.faults.renew(bob.token)
    with pytest.raises(ClaimError, match="claimed by bob"):
        fstore.faults.discard(fault.id, "mine now", by="ana", token=ana.token)
    effort = fstore.faults.effort(fault.id)
    assert effort["claims"] == 2 and set(effort["operator_seconds"]) == {"ana", "bob"}


def test_take_over_of_an_open_fault_is_a_claim_and_a_closed_one_is_refused(
    fstore: DemoStore,
) -> None:
    fault = fstore.faults.report()
    claim = fstore.faults.take_over(fault.id, "bob")
    assert claim.taken_from is None and fstore.faults.get(fault.id).claimed_by == "bob"
    fstore.faults.discard(fault.id, "done", by="bob")
    with pytest.raises(InvalidTransitionError, match="discarded: nothing to take over"):
        fstore.faults.take_over(fault.id, "ana")
    with pytest.raises(ClaimError, match="operator"):
        fstore.faults.take_over(fault.id, " ")


def test_reviews_of_a_held_faults_demos_are_the_holders(fstore: DemoStore) -> None:
    fault = fstore.faults.report(required_demos=2)
    fstore.faults.claim(fault.id, "ana")
    demo = synthetic_episode(8, seed=1, mode="av", fault_id=fault.id)
    fstore.put(demo)
    with pytest.raises(ClaimError, match="claimed by ana: only ana may accept its demos"):
        fstore.faults.check_review(demo.id, "bob", "accept")
    fstore.faults.check_review(demo.id, "ana", "accept")
    loose = synthetic_episode(8, seed=2, mode="vr")
    fstore.put(loose)
    fstore.faults.check_review(loose.id, "bob")  # counts for no fault: anyone may review it
