"""Benchmark demos_store against bare baselines doing the same I/O in the same run.

Store: put+get of 300-step episodes (twin sizes: obs 60, act 6, state 7) through DemoStore
versus a bare baseline that writes the same encoded bytes to a file and inserts one row with
plain sqlite3. The durable pair uses the same primitives on both sides (file fsync, WAL with
synchronous=FULL, one commit per episode); the non-durable pair drops the fsyncs on both.

Zenoh: episodes/s and one-way latency from this process to a receiver process over loopback.
``raw`` puts the encoded bytes (blocking congestion control, as ours) to a callback that takes
the payload. ``stream_stored`` re-publishes stored episodes (EpisodePublisher.publish_stored:
row lookup, file read, checksum, put with attachment) to a receiver that decodes and validates
each one; ``stream_encoded`` publishes Episode objects (encode + put) to the same receiver;
``stream_ingested`` adds EpisodeSubscriber's durable ingestion (fsyncs) on the receiving side.
Latency is measured on paced sends with the system-wide monotonic clock.

Usage: ``python bench/store.py [--json] [--episodes N]``
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh

from demos_store import DemoStore, decode, encode
from demos_store.bus import BusConfig, free_endpoint, open_session
from demos_store.stream import EpisodePublisher, EpisodeSubscriber
from demos_store.synthetic import synthetic_episode

STEPS, OBS, ACT = 300, 60, 6
LATENCY_N = 50
BLOCK = zenoh.CongestionControl.BLOCK  # the default (DROP) loses back-to-back 100 kB puts


def episodes(n: int, offset: int = 0) -> list:
    return [synthetic_episode(STEPS, obs_dim=OBS, act_dim=ACT, seed=offset + i) for i in range(n)]


def bench_store(eps: list, root: Path, durable: bool) -> dict[str, float]:
    with DemoStore(root / "store", durable=durable) as store:
        t0 = time.perf_counter()
        for ep in eps:
            store.put(ep)
        t1 = time.perf_counter()
        for ep in eps:
            store.get(ep.id)
        t2 = time.perf_counter()
    return {"put_s": t1 - t0, "get_s": t2 - t1}


def bench_bare(blobs: list[tuple[str, bytes]], root: Path, durable: bool) -> dict[str, float]:
    directory = root / "bare"
    directory.mkdir()
    conn = sqlite3.connect(directory / "bare.sqlite", isolation_level=None)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute(f"PRAGMA synchronous={'FULL' if durable else 'NORMAL'}")
    conn.execute("CREATE TABLE e (id TEXT PRIMARY KEY, path TEXT, size INTEGER)")
    t0 = time.perf_counter()
    for episode_id, blob in blobs:
        path = directory / f"{episode_id}.ep"
        with open(path, "wb") as f:
            f.write(blob)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        conn.execute("INSERT INTO e VALUES (?, ?, ?)", (episode_id, str(path), len(blob)))
    t1 = time.perf_counter()
    for episode_id, _ in blobs:
        path = conn.execute("SELECT path FROM e WHERE id = ?", (episode_id,)).fetchone()[0]
        with open(path, "rb") as f:
            f.read()
    t2 = time.perf_counter()
    conn.close()
    return {"put_s": t1 - t0, "get_s": t2 - t1}


def _best(runs: list[dict[str, float]]) -> dict[str, float]:
    """Best of the repeats per phase: other load on the machine only ever slows a run down."""
    return {k: min(r[k] for r in runs) for k in runs[0]}


def store_figures(n: int, repeat: int) -> dict[str, object]:
    eps = episodes(n)
    blobs = [(ep.id, encode(ep)) for ep in eps]
    out: dict[str, object] = {"episodes": n, "blob_bytes": len(blobs[0][1]), "repeat": repeat}
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_DIR")) as tmp:
        for durable in (True, False):
            runs: dict[str, list] = {"store": [], "bare": []}
            for rep in range(repeat):  # interleaved, so both sides see the same load
                root = Path(tmp) / f"{durable}-{rep}"
                runs["store"].append(bench_store(eps, root, durable))
                runs["bare"].append(bench_bare(blobs, root, durable))
            ours, bare = _best(runs["store"]), _best(runs["bare"])
            rate = {k: n / (v["put_s"] + v["get_s"]) for k, v in (("store", ours), ("bare", bare))}
            out["durable" if durable else "no_fsync"] = {
                "store_put_per_s": n / ours["put_s"],
                "store_get_per_s": n / ours["get_s"],
                "store_put_get_per_s": rate["store"],
                "bare_put_per_s": n / bare["put_s"],
                "bare_get_per_s": n / bare["get_s"],
                "bare_put_get_per_s": rate["bare"],
                "ratio": rate["store"] / rate["bare"],
            }
    return out


def receiver(mode: str, endpoint: str, n: int, data: str) -> None:
    """Child process: receive ``n`` messages and print their arrival times (monotonic clock)."""
    session = open_session(BusConfig(connect=[endpoint]))
    arrivals: list[float] = []
    done = threading.Event()

    def hit(*_: object) -> None:
        arrivals.append(time.monotonic())
        if len(arrivals) == n - LATENCY_N:
            print("burst", flush=True)  # the sender starts the paced sends only now
        if len(arrivals) == n:
            done.set()

    if mode == "ingested":
        store = DemoStore(data)
        sub = EpisodeSubscriber(session, store, resync_s=None, on_ingest=hit)
    elif mode == "decoded":
        sub = session.declare_subscriber("*/demos/*/*", lambda s: hit(decode(s.payload.to_bytes())))
    else:
        sub = session.declare_subscriber("bench/raw/*", lambda s: hit(s.payload.to_bytes()))
    print("ready", flush=True)
    done.wait(120)
    sub.close() if mode == "ingested" else sub.undeclare()
    print(json.dumps(arrivals), flush=True)
    session.close()


def _remote(mode: str, endpoint: str, n: int, data: str, session, key: str, send) -> dict:
    """Start a receiver process, send n back-to-back then ``LATENCY_N`` paced messages."""
    child = subprocess.Popen(
        [sys.executable, __file__, "--receiver", mode, endpoint, str(n + LATENCY_N), data],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert child.stdout is not None and child.stdout.readline().strip() == "ready"
    probe = session.declare_publisher(key)
    while not probe.matching_status.matching:
        time.sleep(0.01)
    probe.undeclare()
    sent = []
    for i in range(n):
        sent.append(time.monotonic())
        send(i)
    assert child.stdout.readline().strip() == "burst"
    for i in range(n, n + LATENCY_N):
        time.sleep(0.02)
        sent.append(time.monotonic())
        send(i)
    arrivals = json.loads(child.stdout.readline())
    child.wait(30)
    if len(arrivals) != n + LATENCY_N:
        raise RuntimeError(f"{mode}: received {len(arrivals)} of {n + LATENCY_N}")
    latency = [arrivals[i] - sent[i] for i in range(n, n + LATENCY_N)]
    return {
        "per_s": n / (arrivals[n - 1] - sent[0]),
        "latency_p50_ms": statistics.median(latency) * 1e3,
    }


def zenoh_figures(n: int, repeat: int) -> dict[str, object]:
    eps = episodes(n + LATENCY_N, offset=10_000)
    blobs = [encode(ep) for ep in eps]
    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=[endpoint]))
    out: dict[str, object] = {"episodes": n, "blob_bytes": len(blobs[0]), "repeat": repeat}
    pub = EpisodePublisher(session)
    source = DemoStore(Path(tempfile.mkdtemp(dir=os.environ.get("BENCH_DIR"))), durable=False)
    for ep in eps:
        source.put(ep)
    replay = EpisodePublisher(session, source, prefix="replay")

    def raw(i: int) -> None:
        session.put(f"bench/raw/{i}", blobs[i], congestion_control=BLOCK)

    modes = {  # name: (receiver kind, a key its subscription matches, send one)
        "raw": ("raw", "bench/raw/x", raw),
        "stream_stored": (
            "decoded",
            "replay/demos/vr/x",
            lambda i: replay.publish_stored(eps[i].id),
        ),
        "stream_encoded": ("decoded", "avstudio/demos/vr/x", lambda i: pub.publish(eps[i])),
        "stream_ingested": ("ingested", "avstudio/demos/vr/x", lambda i: pub.publish(eps[i])),
    }
    runs: dict[str, list] = {mode: [] for mode in modes}
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_DIR")) as tmp:
        try:
            for rep in range(repeat):
                for mode, (kind, key, send) in modes.items():
                    data = str(Path(tmp) / f"{mode}-{rep}")
                    runs[mode].append(_remote(kind, endpoint, n, data, session, key, send))
        finally:
            replay.close()
            source.close()
            session.close()
    for mode, results in runs.items():
        out[mode] = {
            "per_s": max(r["per_s"] for r in results),
            "latency_p50_ms": min(r["latency_p50_ms"] for r in results),
        }
    for key in ("stream_stored", "stream_encoded", "stream_ingested"):
        out[key]["ratio_per_s"] = out[key]["per_s"] / out["raw"]["per_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs (noisy hosts)")
    parser.add_argument("--receiver", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.receiver:
        mode, endpoint, n, data = args.receiver
        receiver(mode, endpoint, int(n), data)
        return
    figures = {
        "steps_per_episode": STEPS,
        "store": store_figures(args.episodes, args.repeat),
        "zenoh": zenoh_figures(args.episodes, args.repeat),
    }
    if args.json:
        print(json.dumps(figures, indent=1))
        return
    s, z = figures["store"], figures["zenoh"]
    print(
        f"{STEPS}-step episodes, {s['blob_bytes'] / 1e3:.0f} kB each, {args.episodes} episodes, "
        f"best of {args.repeat}"
    )
    for mode in ("durable", "no_fsync"):
        f = s[mode]
        print(
            f"store {mode:9s} put {f['store_put_per_s']:7.0f}/s get {f['store_get_per_s']:7.0f}/s"
            f" put+get {f['store_put_get_per_s']:7.0f}/s | bare put {f['bare_put_per_s']:7.0f}/s"
            f" get {f['bare_get_per_s']:7.0f}/s put+get {f['bare_put_get_per_s']:7.0f}/s"
            f" | ratio {f['ratio']:.2f}"
        )
    for key in ("raw", "stream_stored", "stream_encoded", "stream_ingested"):
        f = z[key]
        ratio = f" | ratio {f['ratio_per_s']:.2f}" if "ratio_per_s" in f else ""
        print(
            f"zenoh {key:16s} {f['per_s']:7.0f} episodes/s, "
            f"latency p50 {f['latency_p50_ms']:.2f} ms{ratio}"
        )


if __name__ == "__main__":
    main()
