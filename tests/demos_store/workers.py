"""Child processes for the multi-process tests (run as a script, one role per process).

Each role prints one JSON line per event on stdout and takes JSON commands on stdin, so a
test can drive it step by step or kill it with SIGKILL at any moment.
"""

from __future__ import annotations

import json
import sys
import time

from demos_store import ClaimError, DemoStore, InvalidTransitionError
from demos_store.synthetic import synthetic_episode


def say(**message: object) -> None:
    print(json.dumps(message), flush=True)


def commands():
    for line in sys.stdin:
        message = json.loads(line)
        if message.get("cmd") == "quit":
            return
        yield message


def writer(data: str, trial: str) -> None:
    """Store episodes (and reviews, scenes) as fast as possible until killed."""
    store = DemoStore(data)
    say(ready=True, recovery=store.recovery.as_dict())
    for i in range(100_000):
        steps = 20 + (i * 37 + int(trial) * 11) % 400
        ep = synthetic_episode(steps, seed=int(trial) * 1000 + i, id=f"t{trial}i{i}")
        store.put(ep)
        say(committed=ep.id)
        if i % 3 == 0:
            store.accept(ep.id, reviewer="w")
            say(accepted=ep.id)
        if i % 5 == 0:
            store.put_scene(ep.id.encode() * 500, {"i": i}, scene_id=f"s{ep.id}")
            say(scene=f"s{ep.id}")


def claimer(data: str, operator: str) -> None:
    """Claim faults on command; report which ones this process won.

    A command's ``"skew"`` (seconds) moves this process's store clock ahead, so a test can
    let a lease run out without sleeping through it.
    """
    skew = 0.0
    store = DemoStore(data, clock=lambda: time.time() + skew)
    say(ready=True)
    for message in commands():
        skew = float(message.get("skew", skew))
        won, lost = [], []
        starts = message.get("at") or [0.0] * len(message["faults"])
        for fault_id, start in zip(message["faults"], starts, strict=True):
            time.sleep(max(0.0, start - time.time()))  # racers start together: the race, not a wait
            try:
                store.faults.claim(fault_id, operator, lease_s=float(message.get("lease", 60)))
                won.append(fault_id)
            except (ClaimError, InvalidTransitionError):
                lost.append(fault_id)
        say(won=won, lost=lost)


def publisher(data: str, endpoint: str, prefix: str) -> None:
    from demos_store.bus import BusConfig, open_session
    from demos_store.stream import EpisodePublisher

    session = open_session(BusConfig(listen=[endpoint], prefix=prefix))
    store = DemoStore(data)
    pub = EpisodePublisher(session, store, prefix=prefix)
    say(ready=True, source=store.uid)
    for message in commands():
        ids = []
        for seed in range(message["seed"], message["seed"] + message["n"]):
            ep = synthetic_episode(message.get("steps", 30), seed=seed, id=f"e{seed}")
            pub.publish(ep)
            ids.append(ep.id)
        say(ids=ids)
    pub.close()
    session.close()


def subscriber(data: str, endpoint: str, prefix: str) -> None:
    from demos_store.bus import BusConfig, open_session
    from demos_store.stream import EpisodeSubscriber

    session = open_session(BusConfig(connect=[endpoint], prefix=prefix))
    store = DemoStore(data)
    sub = EpisodeSubscriber(session, store, prefix=prefix, resync_s=0.5)
    say(ready=True)
    for _ in commands():
        sub.drain()
        say(count=store.count(), **sub.stats_dict())
    sub.close()
    session.close()


if __name__ == "__main__":
    role, *args = sys.argv[1:]
    {"writer": writer, "claimer": claimer, "publisher": publisher, "subscriber": subscriber}[role](
        *args
    )
