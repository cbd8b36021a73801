"""A small studio history in a real store, with known human times (effort tests share it).

- ana: three VR demos — 30 s by the recorder's clock (accepted), 41 steps of old-style wall
  time = 2 s (rejected), one step at control_dt 0.1 s (pending).
- bob: claims fault f1 at t=1000, records two AV demos (20 s and 10 s), accepts both at t=1120:
  the fault resolves, his claim ran 120 s (> 30 s of teleop), so the demos cost 80 s and 40 s.
- cat: claims f2 at t=1200 and releases it at 1250 without a demo: 50 s, no demos; one AV
  takeover demo on f2 later: 40 s of recording, 30 of its 40 steps driven by the policy → 10 s.
- one rollout by the policy: never a demo.
"""

from __future__ import annotations

from pathlib import Path

from demos_store import DemoStore
from demos_store.synthetic import synthetic_episode
from tests.clock import Clock

T0 = 1.7e9  # episodes' created_at base (the claims run on the store's clock from 1000)


def build_history(path: Path) -> Path:
    clock = Clock(900.0)
    with DemoStore(path, durable=False, clock=clock) as store:
        store.put_scene(b"snap", {}, scene_id="scene1")
        ana = dict(operator="ana", mode="vr")
        store.put(
            synthetic_episode(
                10, seed=1, id="ana-rec", created_at=T0 + 1, extra={"recording_s": 30.0}, **ana
            )
        )
        store.put(synthetic_episode(41, seed=2, id="ana-old", created_at=T0 + 2, **ana))
        one = synthetic_episode(1, seed=3, id="ana-one", created_at=T0 + 3, **ana)
        one.extra = {"control_dt": 0.1}
        store.put(one)
        store.accept("ana-rec", reviewer="ana")
        store.reject("ana-old", reviewer="ana")

        store.faults.report(fault_id="f1", scene_id="scene1", required_demos=2)
        store.faults.report(fault_id="f2", scene_id="scene1", required_demos=1)
        clock.now = 1000.0
        store.faults.claim("f1", "bob")
        for n, seconds in ((1, 20.0), (2, 10.0)):
            store.put(
                synthetic_episode(
                    8, seed=10 + n, id=f"bob-{n}", mode="av", operator="bob", fault_id="f1",
                    created_at=T0 + 10 + n, extra={"recording_s": seconds},
                )
            )  # fmt: skip
        clock.now = 1120.0
        store.accept("bob-1", reviewer="bob")
        store.accept("bob-2", reviewer="bob")  # the second accept resolves f1

        clock.now = 1200.0
        token = store.faults.claim("f2", "cat").token
        clock.now = 1250.0
        store.faults.release(token)
        store.put(
            synthetic_episode(
                40, seed=20, id="cat-takeover", mode="av", operator="cat", fault_id="f2",
                created_at=T0 + 20,
                extra={"recording_s": 40.0, "input_sources": {"policy": 30, "keyboard": 10}},
            )
        )  # fmt: skip
        store.put(
            synthetic_episode(
                30, seed=30, id="roll-1", mode="rollout", operator="policy", label=0,
                created_at=T0 + 30,
            )
        )  # fmt: skip
    return path
