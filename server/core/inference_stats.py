"""What the inference runner keeps in ``<data>/inference.sqlite``: every episode, every run.

Episodes aggregate into success statistics per policy version (with Wilson 95 % intervals,
plotted by :func:`stats_png`); each run's record is saved as it changes, so the run list and
its figures survive a restart of the studio (a run the studio stopped in the middle of comes
back ``interrupted``).
"""

from __future__ import annotations

import io
import json
import math
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

Z95 = 1.959963984540054


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate (95 % by default); (0, 1) without episodes."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # the interval holds p; at 0 % or 100 % the float error of centre ± half (≈ 1e-17) must not
    # put a bound on the wrong side of the rate
    return (min(max(0.0, centre - half), p), max(min(1.0, centre + half), p))


class InferenceStats:
    """One row per inference episode in ``<data>/inference.sqlite``; aggregates per version."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.Lock()
        self._conn = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute(
            "CREATE TABLE IF NOT EXISTS inference_episodes (run_id TEXT NOT NULL, "
            "policy_version TEXT NOT NULL, seed INTEGER, success INTEGER NOT NULL, "
            "length INTEGER NOT NULL, return REAL NOT NULL, collision TEXT, fault_id TEXT, "
            "t REAL NOT NULL)"
        )
        self._conn.execute(
            "CREATE TABLE IF NOT EXISTS inference_runs (id TEXT PRIMARY KEY, "
            "created_at REAL NOT NULL, record TEXT NOT NULL)"
        )

    def save_run(self, record: dict[str, Any]) -> None:
        """Insert or replace a run's record (``InferenceRun.record()``)."""
        with self._lock:
            self._conn.execute(
                "INSERT OR REPLACE INTO inference_runs VALUES (?, ?, ?)",
                (record["id"], float(record["created_at"]), json.dumps(record)),
            )

    def runs(self, limit: int) -> list[dict[str, Any]]:
        """The newest ``limit`` run records, oldest first."""
        with self._lock:
            rows = self._conn.execute(
                "SELECT record FROM inference_runs ORDER BY created_at DESC LIMIT ?", (limit,)
            ).fetchall()
        return [json.loads(r[0]) for r in reversed(rows)]

    def add(self, run_id: str, version: str, seed: int, result: dict[str, Any]) -> None:
        with self._lock:
            self._conn.execute(
                "INSERT INTO inference_episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    run_id,
                    version,
                    int(seed),
                    int(bool(result["success"])),
                    int(result["length"]),
                    float(result["return"]),
                    result.get("collision"),
                    result.get("fault_id"),
                    time.time(),
                ),
            )

    def per_version(self) -> list[dict[str, Any]]:
        """Per policy version (oldest first): episodes, successes, rate, Wilson 95 %, lengths."""
        with self._lock:
            rows = self._conn.execute(
                "SELECT policy_version, COUNT(*), SUM(success), AVG(length), AVG(return), "
                "COUNT(fault_id), MIN(t), MAX(t) FROM inference_episodes "
                "GROUP BY policy_version ORDER BY MIN(t)"
            ).fetchall()
        out = []
        for version, n, wins, length, ret, faults, first, last in rows:
            low, high = wilson(int(wins), int(n))
            out.append(
                {
                    "policy_version": version,
                    "episodes": int(n),
                    "successes": int(wins),
                    "success_rate": int(wins) / int(n),
                    "wilson_95": [low, high],
                    "mean_length": float(length),
                    "mean_return": float(ret),
                    "faults": int(faults),
                    "first_at": float(first),
                    "last_at": float(last),
                }
            )
        return out

    def close(self) -> None:
        with self._lock:
            self._conn.close()


def stats_png(stats: list[dict[str, Any]], width: float = 6.4, height: float = 3.2) -> bytes:
    """Success rate per policy version with its 95 % Wilson interval, as a PNG."""
    from matplotlib.figure import Figure  # no pyplot: no global state, safe off the main thread

    fig = Figure(figsize=(width, height), dpi=100)
    ax = fig.add_subplot()
    if not stats:
        ax.text(0.5, 0.5, "no inference runs yet", ha="center", va="center", color="0.4")
        ax.set_axis_off()
    else:
        x = np.arange(len(stats))
        rate = np.array([s["success_rate"] for s in stats]) * 100
        low = np.array([s["wilson_95"][0] for s in stats]) * 100
        high = np.array([s["wilson_95"][1] for s in stats]) * 100
        ax.bar(x, rate, color="#2f6db5", alpha=0.8, width=0.6)
        # matplotlib refuses a negative yerr: clip at 0 (bounds from elsewhere may cross the rate)
        yerr = np.clip([rate - low, high - rate], 0.0, None)
        ax.errorbar(x, rate, yerr=yerr, fmt="none", ecolor="k", capsize=4)
        for i, s in enumerate(stats):
            ax.text(
                i,
                min(high[i] + 2, 104),
                f"{s['successes']}/{s['episodes']}",
                ha="center",
                fontsize=8,
            )
        ax.set_xticks(x, [s["policy_version"] for s in stats], rotation=20, ha="right", fontsize=7)
        ax.set_ylim(0, 110)
        ax.set_ylabel("success rate (%)")
        ax.set_title("Inference success per policy version (95 % Wilson interval)", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
