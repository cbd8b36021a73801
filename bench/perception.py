"""Accuracy and speed of the perception pipeline on seeded synthetic bins from the twin's sensor.

    python bench/perception.py [--scenes 50] [--baseline-scenes 6] [--json]

Scenes alternate between the benchmark bin (10 shifting rods) and a mixed bin (4 rods,
3 flange discs, 3 L-brackets), each a physics-settled fill seen by the default overhead
camera (1024×768, 0.75 m, industrial-stereo noise). Per part type: recall of parts with at
least 50 % of their surface visible whose estimate has ADD-S < 10 % of the part diameter
(the strict variant: symmetry-aware ADD < 10 %), mean translation / rotation error
(symmetry-aware) of the matched parts, false positives (estimates matching no part), and the
time per scene by stage. The baseline is plain open3d (DBSCAN + FPFH + RANSAC + ICP), run on
the first ``--baseline-scenes`` (6) scenes of the same run; ratio = classical / baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import defaultdict

import numpy as np

import twin
from twin.perception.baseline import FpfhRansacEstimator
from twin.perception.estimator import ClassicalEstimator
from twin.perception.frames import observation_from_frame
from twin.perception.metrics import add_s, add_sym, pose_errors
from twin.perception.pipeline import resolve_models
from twin.sensor import VirtualSensor

SCENES = {"rods": "shifting_rod:10", "mixed": "shifting_rod:4,flange_disc:3,l_bracket:3"}


def _centre(frame, k, model) -> np.ndarray:
    pose = frame.part_poses[k]
    return pose[:3, :3] @ model.centre + pose[:3, 3]


def evaluate(frame, extrinsics, estimates, models) -> dict:
    """Greedy ADD-S matching of estimates to the true parts of one frame."""
    by_name = {m.name: m for m in models}
    pairs = []
    for k, name in enumerate(frame.part_names):
        if not frame.in_bin[k]:
            continue
        model = by_name[name]
        for j, est in enumerate(estimates):
            if est.name == name:
                pose = extrinsics @ est.pose
                # ADD-S >= centre distance - diameter: far pairs cannot match (and cost most)
                apart = np.linalg.norm(
                    pose[:3, :3] @ model.centre + pose[:3, 3] - _centre(frame, k, model)
                )
                if apart > 1.1 * model.diameter:
                    continue
                pairs.append((add_s(model, pose, frame.part_poses[k]), k, j))
    pairs.sort()
    used_gt, used_est, match = set(), set(), {}
    for dist, k, j in pairs:
        model = by_name[frame.part_names[k]]
        if k in used_gt or j in used_est or dist >= 0.1 * model.diameter:
            continue
        used_gt.add(k)
        used_est.add(j)
        match[k] = j
    rows = []
    for k, name in enumerate(frame.part_names):
        if not frame.in_bin[k] or frame.visible_fraction[k] < 0.5:
            continue
        model = by_name[name]
        row = {"class": name, "hit": k in match, "strict": False}
        if k in match:
            pose = extrinsics @ estimates[match[k]].pose
            t_err, r_err = pose_errors(model, pose, frame.part_poses[k])
            row.update(
                t_err=t_err,
                r_err=r_err,
                strict=add_sym(model, pose, frame.part_poses[k]) < 0.1 * model.diameter,
            )
        rows.append(row)
    fps = [estimates[j].name for j in range(len(estimates)) if j not in used_est]
    return {"rows": rows, "false_positives": fps}


def run(n_scenes: int, n_baseline: int) -> dict:
    models = resolve_models(["shifting_rod", "flange_disc", "l_bracket"])
    envs = {
        kind: twin.BinPickingEnv(fill_cache_dir=None, pool_size=n_scenes, parts=parts)
        for kind, parts in SCENES.items()
    }
    sensors = {kind: VirtualSensor(env.scene) for kind, env in envs.items()}
    estimators = {"classical": ClassicalEstimator(), "baseline": FpfhRansacEstimator()}
    stats = {name: defaultdict(list) for name in estimators}
    fps = {name: defaultdict(int) for name in estimators}
    times = {name: defaultdict(list) for name in estimators}
    points = []
    kinds = list(SCENES)
    for i in range(n_scenes):
        kind = kinds[i % len(kinds)]
        env, sensor = envs[kind], sensors[kind]
        env.reset(seed=i, options={"fill_index": i})
        frame = sensor.capture(env.data, seed=i)
        obs = observation_from_frame(frame, env.scene)
        points.append(len(obs.points))
        for name, estimator in estimators.items():
            if name == "baseline" and i >= n_baseline:
                continue
            result = estimator.estimate(obs, models)
            for stage, sec in result.timings.items():
                times[name][stage].append(sec)
            times[name]["total"].append(result.total_time)
            ev = evaluate(frame, obs.extrinsics, result.estimates, models)
            for row in ev["rows"]:
                stats[name][row["class"]].append(row)
            for cls in ev["false_positives"]:
                fps[name][cls] += 1
    return summarize(stats, fps, times, points, n_scenes, n_baseline)


def summarize(stats, fps, times, points, n_scenes, n_baseline) -> dict:
    out = {
        "scenes": n_scenes,
        "baseline_scenes": min(n_baseline, n_scenes),
        "points_per_scene": {"mean": int(np.mean(points)), "min": min(points), "max": max(points)},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }
    for name in stats:
        if not times[name]["total"]:
            continue
        per_class = {}
        all_rows = []
        for cls, rows in sorted(stats[name].items()):
            all_rows += rows
            hits = [r for r in rows if r["hit"]]
            per_class[cls] = {
                "parts": len(rows),
                "recall": round(len(hits) / len(rows), 4) if rows else None,
                "recall_strict": round(sum(r["strict"] for r in rows) / len(rows), 4),
                "mean_t_err_mm": round(1000 * np.mean([r["t_err"] for r in hits]), 2)
                if hits
                else None,
                "mean_r_err_deg": round(float(np.degrees(np.mean([r["r_err"] for r in hits]))), 2)
                if hits
                else None,
                "false_positives": fps[name].get(cls, 0),
            }
        n_hit = sum(r["hit"] for r in all_rows)
        out[name] = {
            "recall": round(n_hit / len(all_rows), 4) if all_rows else None,
            "recall_strict": round(sum(r["strict"] for r in all_rows) / len(all_rows), 4)
            if all_rows
            else None,
            "false_positives": int(sum(fps[name].values())),
            "per_class": per_class,
            "time_s": {k: round(float(np.mean(v)), 4) for k, v in times[name].items()},
            "time_max_s": round(float(np.max(times[name]["total"])), 4),
        }
    base = out.get("baseline", {}).get("time_s", {}).get("total")
    if base:
        out["speed_ratio_classical_over_baseline"] = round(
            out["classical"]["time_s"]["total"] / base, 3
        )
        out["recall_ratio_classical_over_baseline"] = round(
            out["classical"]["recall"] / max(out["baseline"]["recall"], 1e-9), 3
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=50)
    parser.add_argument("--baseline-scenes", type=int, default=6)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    started = time.perf_counter()
    result = run(args.scenes, args.baseline_scenes)
    result["wall_s"] = round(time.perf_counter() - started, 1)
    if args.json:
        print(json.dumps(result))
        return
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
