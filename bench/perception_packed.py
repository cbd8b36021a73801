"""The "packed boxes in a foreign tote" set: the old pipeline beside the new, on the same scenes.

    python bench/perception_packed.py [--scenes 32] [--out DIR] [--json]

Writes (or reuses) a BOP-format set of seeded packed scenes seen by the structured-light twin
sensor (twin/perception/synthetic.py: write_packed_set), then scores on every scene, with
`twin.perception.evaluate.evaluate_bop`:

- old: the classical estimator with the old unknown-bin path (large planes removed), depth only;
- new: `--bin auto` (container from its walls) and the RGB-D estimator (colour + depth).

Recall and precision of visible instances (visib_fract >= 0.5), rotation-strict recall (MSSD <
10 % of the diameter under the models' symmetries), ADD-S / MSSD medians and time per scene
(in process, models built once). The same as `avstudio perceive eval --bop DIR [--bin planes
--no-color]`.

Each run also reports the estimator's CPU time per frame (`time.process_time`, the first frame
left out: it builds the models' tables), which a loaded machine inflates far less than wall
time. `--ablate-turns` adds the RGB-D estimator without its face-up step (near-square boxes)
in the same process; `--rolled F` writes a set where a share F of the near-square boxes lies
on its other long side (a check that the face-up step is not biased to the usual face).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from twin.perception.data import Observation, PerceptionResult
from twin.perception.estimator import ClassicalEstimator, PoseEstimator
from twin.perception.evaluate import EvalConfig, evaluate_bop
from twin.perception.rgbd import RgbdEstimator
from twin.perception.synthetic import write_packed_set


class CpuTimed(PoseEstimator):
    """Records the CPU time of each frame the wrapped estimator sees."""

    def __init__(self, inner: PoseEstimator) -> None:
        self.inner, self.cpu_s = inner, []
        self.name = getattr(inner, "name", "estimator")

    def estimate(self, observation: Observation, models: list) -> PerceptionResult:
        started = time.process_time()
        result = self.inner.estimate(observation, models)
        self.cpu_s.append(time.process_time() - started)
        return result

    def summary(self) -> dict:
        import numpy as np

        cpu = self.cpu_s[1:] or self.cpu_s
        return {
            "mean": round(float(np.mean(cpu)), 4),
            "median": round(float(np.median(cpu)), 4),
            "max": round(float(np.max(cpu)), 4),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=32)
    parser.add_argument("--out", default="runs/bench/packed_bop")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--only", choices=("old", "new"), default=None)
    parser.add_argument("--ablate-turns", action="store_true")
    parser.add_argument("--rolled", type=float, default=0.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    out = Path(args.out)
    if not (out / "test").is_dir():
        write_packed_set(out, args.scenes, seed=args.seed, rolled=args.rolled)
    report = {
        "set": str(out),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": list(os.getloadavg()),
    }
    auto = ClassicalEstimator(bin="auto")
    runs = {
        "old": (ClassicalEstimator(bin="planes"), {}),
        "new": (RgbdEstimator(), {"estimator": auto}),
    }
    if args.ablate_turns:
        runs["new_no_turns"] = (RgbdEstimator(resolve_turns=False), {"estimator": auto})
    for name, (est, extra) in runs.items():
        if args.only not in (None, name.split("_")[0]):
            continue
        timed = CpuTimed(est)
        kwargs = {"color_estimator": timed, **extra} if extra else {"estimator": timed}
        started = time.perf_counter()
        report[name] = evaluate_bop(out, config=EvalConfig(limit=args.scenes), **kwargs)
        report[name]["wall_s"] = round(time.perf_counter() - started, 1)
        report[name]["cpu_s_per_frame"] = timed.summary()
    report["load_average_end"] = list(os.getloadavg())
    print(json.dumps(report) if args.json else json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
