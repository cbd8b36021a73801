"""kill -9 of a writer at random points: the store opens, nothing partial, nothing acked lost."""

from __future__ import annotations

import json
import random
import time
from pathlib import Path

from demos_store import DemoStore
from demos_store.synthetic import synthetic_episode

TRIALS = 24


def test_kill_9_writer_never_tears_an_episode(tmp_path: Path, workers) -> None:
    data = tmp_path / "data"
    rng = random.Random(1234)
    acked: dict[str, str] = {}  # id -> what the writer had confirmed ("committed"/"accepted")
    scenes: set[str] = set()
    repairs: list[int] = []
    for trial in range(TRIALS):
        writer = workers("writer", str(data), str(trial))
        assert writer.read()["ready"]
        # The kill moment: after a random number of acknowledged events (progress, not time,
        # so a busy machine still exercises real work), then a random jitter to land mid-write.
        early = [writer.read() for _ in range(rng.randint(4, 9))]  # >= 2 episodes
        time.sleep(rng.uniform(0.0, 0.02))  # a random kill moment inside the next write: not a wait
        writer.kill()
        lines = [json.dumps(e) for e in early] + list(writer.proc.stdout)
        for line in lines:  # everything printed before the kill was acknowledged
            event = json.loads(line)
            if "committed" in event:
                acked.setdefault(event["committed"], "committed")
            elif "accepted" in event:
                acked[event["accepted"]] = "accepted"
            elif "scene" in event:
                scenes.add(event["scene"])

        with DemoStore(data) as store:  # always opens; recovery ran exclusively
            assert store.recovery.exclusive
            repairs.append(len(store.recovery.removed_tmp) + len(store.recovery.quarantined))
            assert not store.recovery.missing and not store.recovery.corrupt
            rows = {r.id: r for r in store.list()}
            assert set(acked) <= set(rows), "an acknowledged episode was lost"
            mine = {i for i in rows if i.startswith(f"t{trial}i")}
            assert len(mine - set(acked)) <= 1  # at most the put in flight: committed, unacked
            for episode_id in sorted(mine):
                record = rows[episode_id]
                t, i = (int(x) for x in episode_id[1:].split("i"))
                steps = 20 + (i * 37 + t * 11) % 400
                expected = synthetic_episode(steps, seed=t * 1000 + i, id=episode_id)
                got = store.get(episode_id)  # checksum verified
                got.status = expected.status
                assert got == expected
                if acked.get(episode_id) == "accepted":
                    assert record.status == "accepted"
            referenced = {r[0] for r in store._conn().execute("SELECT blob FROM episodes")}
            referenced |= {r[0] for r in store._conn().execute("SELECT blob FROM scenes")}
            on_disk = {p.name for p in store.episodes_dir.iterdir()}
            on_disk |= {p.name for p in store.scenes_dir.iterdir()}
            assert on_disk == referenced, "temp files or unreferenced blobs remain visible"
            for scene_id in scenes:
                store.get_scene(scene_id)
    with DemoStore(data, verify="full") as store:
        assert not store.recovery.missing and not store.recovery.corrupt
        assert store.count() >= len(acked) > TRIALS  # the writers did real work
    print(f"recovery repaired something after {sum(map(bool, repairs))} of {TRIALS} kills")
