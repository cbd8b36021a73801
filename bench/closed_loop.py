"""Closed-loop latencies: hand-off rate, and a trainer-service job from submit to hot reload.

    .venv/bin/python bench/closed_loop.py [--steps 2048] [--json]

The trainer service runs in this process (two Zenoh sessions over loopback, the service's in
client mode), its worker in a spawned process, on the tiny reach env of the tests, so the
figures are the loop's own overhead, not learning time. Baseline: the same training run
called directly with `trainer.train.train` in this process.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.handoff import TcpTargetPublisher
from trainer.policies import PolicyRegistry
from trainer.service import TrainerService
from trainer.service_client import TrainingClient
from trainer.signing import new_keypair

ENV = "tests.trainer.reach_env:avstudio-test/Reach-v0"
SMALL = {"env.id": ENV, "env.n_envs": 2, "hyperparameters.n_steps": 256,
         "hyperparameters.batch_size": 128, "checkpoint_interval": 512}  # fmt: skip


def handoff_rate(a, b, n: int = 5000) -> dict:
    got: queue.Queue = queue.Queue()
    sub = b.declare_subscriber("avstudio/robot/tcp_target", lambda s: got.put(1))
    pub = TcpTargetPublisher(a)
    while got.empty():  # route up
        pub.publish([0.1, 0.2, 0.3], [1, 0, 0, 0])
        time.sleep(0.01)
    while not got.empty():
        got.get()
    start = time.perf_counter()
    for i in range(n):
        pub.publish([0.1, 0.2, 0.3 + i * 1e-6], [1, 0, 0, 0])
    sent = time.perf_counter() - start
    deadline = time.monotonic() + 5
    received = 0
    while received < n and time.monotonic() < deadline:
        try:
            got.get(timeout=0.5)
            received += 1
        except queue.Empty:
            break
    pub.close()
    sub.undeclare()
    return {"handoff_puts_per_s": round(n / sent), "handoff_received": received, "n": n}


def job_timeline(a, b, steps: int) -> dict:
    data = Path(tempfile.mkdtemp())
    private, public = new_keypair()  # what demos_store.credentials makes for a real pair
    service = TrainerService(b, data / "trainer", resync_s=None, tick_s=0.05, signing_key=private)
    client = TrainingClient(a)
    studio = PolicyRegistry(data / "studio")
    marks: dict[str, float] = {}
    client.on_status(lambda s: marks.setdefault(s["status"], time.perf_counter()))
    client.follow_into(studio, public_key=public)
    t0 = time.perf_counter()
    job_id = client.submit({"method": "rl", "steps": steps, "overrides": SMALL})
    accepted = time.perf_counter()
    while studio.active() is None:
        time.sleep(0.01)
    loaded = time.perf_counter()
    status = client.progress(job_id)
    info = studio.active()
    service.close()
    client.close()
    bundle = len(PolicyRegistry(data / "trainer" / "policies").bundle(info.version, private))
    return {
        "submit_ack_ms": round((accepted - t0) * 1e3, 1),
        "to_running_s": round(marks.get("running", float("nan")) - t0, 2),
        "to_done_s": round(marks.get("done", float("nan")) - t0, 2),
        "to_hot_loaded_s": round(loaded - t0, 2),
        "worker_fps": status.get("fps"),
        "bundle_kb": round(bundle / 1024, 1),
    }


def baseline(steps: int) -> dict:
    import torch as th

    from trainer.config import load_config
    from trainer.train import train

    th.set_num_threads(1)
    config = load_config(Path(__file__).resolve().parents[1] / "configs/rl.yaml", steps=steps)
    config = config.with_overrides(**SMALL)
    start = time.perf_counter()
    train(config, out_dir=tempfile.mkdtemp(), progress_bar=False)
    return {"direct_train_s": round(time.perf_counter() - start, 2)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=2048)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    endpoint = free_endpoint()
    a = open_session(BusConfig(listen=[endpoint]))
    b = open_session(BusConfig(mode="client", connect=[endpoint]))
    out = {"steps": args.steps, **handoff_rate(a, b), **job_timeline(a, b, args.steps)}
    out |= baseline(args.steps)
    b.close()
    a.close()
    print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
