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
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from twin.perception.estimator import ClassicalEstimator
from twin.perception.evaluate import EvalConfig, evaluate_bop
from twin.perception.rgbd import RgbdEstimator
from twin.perception.synthetic import write_packed_set


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=32)
    parser.add_argument("--out", default="runs/bench/packed_bop")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--only", choices=("old", "new"), default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    out = Path(args.out)
    if not (out / "test").is_dir():
        write_packed_set(out, args.scenes, seed=args.seed)
    report = {"set": str(out), "machine": f"{platform.machine()}, {os.cpu_count()} cores"}
    runs = {
        "old": dict(estimator=ClassicalEstimator(bin="planes")),
        "new": dict(estimator=ClassicalEstimator(bin="auto"), color_estimator=RgbdEstimator()),
    }
    for name, kwargs in runs.items():
        if args.only not in (None, name):
            continue
        started = time.perf_counter()
        report[name] = evaluate_bop(out, config=EvalConfig(limit=args.scenes), **kwargs)
        report[name]["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(report) if args.json else json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
