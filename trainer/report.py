"""The experiment report: `report.md` and its PNG plots, from what the experiment stored.

`write_report(out)` reads `out/experiment.json` and each run's `metrics.json` (the training
curves of `trainer.callbacks.TrainingMetrics`) and writes, next to them:

- `reward_curves.png`, `length_curves.png`, `success_curves.png`: training curves over env
  steps per method: mean over runs, ± 1 SD band, 10–90 % quantile band;
- `success_rates.png`: evaluation success per method with Wilson 95 % intervals, and the
  paper's rates;
- `report.md`: the table beside the paper's numbers, p-values, the fault search, the demos,
  seed ranges, notes, the exact command and the configs as run.

- `validation_curves.png` and the sections on deployed policies (`trainer.report_deployed`):
  pooled test success of every run's deployed and final policy per method and budget, the
  reference controllers beside them, seed-level tests, steps to X %, forgetting.

With several budgets the paper-comparable sections (representative run, training curves) show
the largest one. Regenerate a report without rerunning anything:
`python -m trainer.report reports/NAME`.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from trainer.report_deployed import deployed_sections

# Blank et al., FAIM 2022: 10 runs of 3e7 steps, N = 51 inference runs.
PAPER: dict[str, dict[str, float]] = {
    "rl": {"reward": 0.765, "reward_sd": 0.016, "success": 0.7661, "length": 34.0, "grasp": 1.1},
    "rl_il": {
        "reward": 0.833,
        "reward_sd": 0.005,
        "success": 0.8245,
        "length": 117.8,
        "grasp": 5.9,
    },
    "ref": {"reward": 0.865, "reward_sd": 0.006, "success": 0.8438, "length": 97.6, "grasp": 4.9},
}
NAMES = {"rl": "RL (PPO)", "rl_il": "RL-IL", "ref": "REF"}
COLOURS = {"rl": "tab:blue", "rl_il": "tab:orange", "ref": "tab:green"}
CURVES = {
    "reward_mean": ("reward_curves.png", "mean episode reward (training)"),
    "length_mean": ("length_curves.png", "mean episode length (steps)"),
    "success_rate": ("success_curves.png", "success rate (training)"),
}


def curve_bands(metrics: list[dict[str, Any]], key: str) -> dict[str, np.ndarray]:
    """Mean, SD and 10/90 % quantiles over runs of one curve, on a common step grid.

    Runs of one config log at the same steps; otherwise each is interpolated onto the steps
    of the shortest run, within the range every run covers.
    """
    series = [
        (np.array([p["timesteps"] for p in m["curve"]]), np.array([p[key] for p in m["curve"]]))
        for m in metrics
        if m.get("curve")
    ]
    if not series:
        return {}
    grid = min((s[0] for s in series), key=len)
    if not all(len(s[0]) == len(grid) and np.array_equal(s[0], grid) for s in series):
        lo, hi = max(s[0][0] for s in series), min(s[0][-1] for s in series)
        grid = grid[(grid >= lo) & (grid <= hi)]
    values = np.array([np.interp(grid, steps, vals) for steps, vals in series])
    return {
        "steps": grid,
        "mean": values.mean(axis=0),
        "sd": values.std(axis=0),
        "q10": np.quantile(values, 0.1, axis=0),
        "q90": np.quantile(values, 0.9, axis=0),
    }


SPEED_THRESHOLDS = (0.5, 0.8)  # training success levels whose arrival the report times
SPEED_WINDOW = 10  # logged rollouts averaged, so that one lucky rollout does not count


def steps_to_reach(metrics: dict[str, Any], threshold: float, window: int = SPEED_WINDOW):
    """Env steps until the run's training success, averaged over its last `window` logged
    rollouts, first reaches `threshold`; None if it never does.

    What a commissioning engineer waits for: IL's benefit in the twin is mostly here.
    """
    curve = metrics.get("curve") or []
    rates = np.array([np.nan if p.get("success_rate") is None else p["success_rate"]
                      for p in curve], float)  # fmt: skip
    for i in range(len(rates)):
        recent = rates[max(0, i - window + 1) : i + 1]
        if np.isfinite(recent).any() and np.nanmean(recent) >= threshold:
            return int(curve[i]["timesteps"])
    return None


def learning_speed(curves: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, list]]:
    """{method: {"50": [steps per run or None], ...}} for each of SPEED_THRESHOLDS."""
    return {
        m: {f"{100 * t:.0f}": [steps_to_reach(r, t) for r in runs] for t in SPEED_THRESHOLDS}
        for m, runs in curves.items()
    }


def _speed_table(speed: dict[str, dict[str, list]]) -> list[str]:
    levels = [f"{100 * t:.0f}" for t in SPEED_THRESHOLDS]
    mean = {m: {k: float(np.mean(v)) if v and None not in v else None for k, v in by.items()}
            for m, by in speed.items()}  # fmt: skip
    base = mean.get("rl", {})
    lines = [
        "## Learning speed",
        "",
        f"Env steps until a run's training success (mean of its last {SPEED_WINDOW} logged "
        "rollouts) first reaches each level: mean over runs (each run), and the ratio to RL's "
        "mean (below 1: faster).",
        "",
        "| method | " + " | ".join(f"{k} % | × RL" for k in levels) + " |",
        "|---|" + "---|---|" * len(levels),
    ]
    for m, by in speed.items():
        cells = []
        for k in levels:
            runs = ", ".join("never" if v is None else f"{v / 1000:.0f}k" for v in by[k])
            avg, ref = mean[m][k], base.get(k)
            cells.append(f"{avg / 1000:.0f}k ({runs})" if avg is not None else f"— ({runs})")
            cells.append(f"{avg / ref:.2f}" if avg is not None and ref else "—")
        lines.append(f"| {_name(m)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _name(method: str) -> str:
    return NAMES.get(method, method)


def plot_curves(curves: dict[str, list[dict[str, Any]]], key: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    for method, metrics in curves.items():
        bands = curve_bands(metrics, key)
        if not bands:
            continue
        colour = COLOURS.get(method)
        x = bands["steps"]
        ax.fill_between(x, bands["q10"], bands["q90"], color=colour, alpha=0.15, lw=0)
        ax.fill_between(
            x, bands["mean"] - bands["sd"], bands["mean"] + bands["sd"], color=colour, alpha=0.3,
            lw=0,
        )  # fmt: skip
        ax.plot(
            x,
            bands["mean"],
            color=colour,
            label=f"{_name(method)} ({len(metrics)} run{'s' * (len(metrics) > 1)})",
        )
    switch = next((m[0].get("dense_until") for m in curves.values() if m), None)
    if switch:
        ax.axvline(switch, color="grey", ls=":", lw=1, label="dense shaping off")
    ax.set_xlabel("env steps")
    ax.set_ylabel(CURVES[key][1])
    ax.set_title("mean; band: ± 1 SD (dark), 10–90 % quantiles (light)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_success(evaluation: dict[str, dict[str, Any]], path: Path) -> None:
    methods = list(evaluation)
    rates = np.array([evaluation[m]["success_rate"] for m in methods])
    lo = np.array([evaluation[m]["wilson_95"][0] for m in methods])
    hi = np.array([evaluation[m]["wilson_95"][1] for m in methods])
    x = np.arange(len(methods))
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.bar(x, rates * 100, color=[COLOURS.get(m, "grey") for m in methods], alpha=0.8)
    # Wilson bounds at 0 or N successes can sit a rounding error inside the rate
    err = np.clip([(rates - lo) * 100, (hi - rates) * 100], 0.0, None)
    ax.errorbar(x, rates * 100, yerr=err, fmt="none",
                ecolor="black", capsize=5, label="Wilson 95 %")  # fmt: skip
    paper = [(i, PAPER[m]["success"] * 100) for i, m in enumerate(methods) if m in PAPER]
    if paper:
        xs, ys = zip(*paper, strict=True)
        ax.scatter(xs, ys, marker="_", s=600, color="red", label="paper")
    n = evaluation[methods[0]]["n_episodes"]
    ax.set_xticks(x, [_name(m) for m in methods])
    ax.set_ylabel(f"success rate, % (N = {n} held-out episodes)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="best")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.2f} %"


def _num(x: float | None, digits: int = 3) -> str:
    return "—" if x is None or x != x else f"{x:.{digits}f}"


def _first(ev: dict[str, Any]) -> str:
    """The paper-comparable figure: success on the first 51 test scenes (older reports: —)."""
    first = ev.get("paper_n")
    if not first or not first["n"]:
        return "—"
    return f"{_pct(first['successes'] / first['n'])} ({first['successes']}/{first['n']})"


def _result_table(s: dict[str, Any]) -> list[str]:
    rows = [
        "| method | runs × steps | final training reward, mean (SD) | paper | success "
        "[Wilson 95 %] | first 51 scenes | paper | mean episode length | paper | grasp "
        "duration | paper | mean return |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in s["methods"]:
        runs, ev, paper = s["runs"][m], s["evaluation"][m], PAPER.get(m, {})
        rewards = np.array([r["final_reward"] for r in runs])
        lo, hi = ev["wilson_95"]
        grasp = ev["mean_grasp_duration"]
        paper_grasp = f"{paper['grasp']:.1f} s" if "grasp" in paper else "—"
        rows.append(
            f"| {_name(m)} | {len(runs)} × {runs[0]['num_timesteps']} | "
            f"{_num(float(rewards.mean()))} ({_num(float(rewards.std()))}) | "
            f"{_num(paper.get('reward'))} ({_num(paper.get('reward_sd'))}) | "
            f"{_pct(ev['success_rate'])} ({ev['successes']}/{ev['n_episodes']}) "
            f"[{_pct(lo)}, {_pct(hi)}] | {_first(ev)} | {_pct(paper.get('success'))} | "
            f"{_num(ev['mean_length'], 1)} | {_num(paper.get('length'), 1)} | "
            f"{'—' if grasp is None else f'{grasp:.2f} s'} | "
            f"{paper_grasp} | "
            f"{_num(ev['mean_return'])} |"
        )
    return rows


def _headline(s: dict[str, Any]) -> list[str]:
    """The issue's target: ≤ 1e6 steps, RL-IL and REF beat RL (p < 0.05), REF ≥ 90 %."""
    ev, p = s["evaluation"], s["p_values"]
    if not {"rl", "ref"} <= set(ev):
        return []
    steps = max(r["num_timesteps"] for runs in s["runs"].values() for r in runs)
    lines = [f"- steps per run ≤ 1e6: {'yes' if steps <= 1_000_000 else 'no'} ({steps})"]
    for m in ("rl_il", "ref"):
        if m in ev:
            pv = p.get(f"rl vs {m}", p.get(f"{m} vs rl"))
            beats = ev[m]["success_rate"] > ev["rl"]["success_rate"] and pv < 0.05
            lines.append(f"- {_name(m)} beats RL with p < 0.05: {'yes' if beats else 'no'} "
                         f"(p = {pv:.4f})")  # fmt: skip
    ref = ev["ref"]["success_rate"]
    lines.append(f"- REF ≥ 90 %: {'yes' if ref >= 0.9 else 'no'} ({_pct(ref)})")
    return ["## Headline target", "", *lines, ""]


def _collection(s: dict[str, Any]) -> list[str]:
    lines = ["## Demonstrations and faults", ""]
    d = s.get("demos")
    if d:
        lines.append(
            f"- Random-scene demos (scripted demonstrator, operator `sim-demonstrator`, device "
            f"`scripted`, mode `vr`): {d['accepted']} accepted of {d['attempts']} recorded "
            f"({d['rejected']} failed grasps rejected; wanted {d['wanted']})."
        )
    f, c = s.get("fault_search"), s.get("clearance")
    if f:
        outcome = "short of the target" if f["short"] else "target reached"
        lines.append(
            f"- Fault search: RL's representative policy `{f['policy_version']}` ran "
            f"{f['episodes']} fault-search episodes (budget {f['budget']}) and failed "
            f"{f['found']} times (wanted {f['wanted']}: {outcome}). Each failure is a fault "
            "with its start-of-episode snapshot and failing rollout."
        )
    if c:
        lines.append(
            f"- Clearance (mode `av`, from each fault's snapshot): {c['demos_accepted']} demos "
            f"accepted, {c['demos_rejected']} rejected; {c['resolved']} of {c['faults']} "
            "faults resolved."
        )
    st = s["store"]
    lines += [
        f"- Store: {st['accepted_vr']} accepted vr, {st['accepted_av']} accepted av, "
        f"{st['rollouts']} rollouts, {st['faults']} faults ({st['resolved_faults']} resolved).",
        "",
    ]
    return lines


def render(s: dict[str, Any], out: Path, speed: dict[str, dict[str, list]] | None = None) -> str:
    """The markdown of the report (config texts are read from `out`; `speed`: see
    `learning_speed`, left out when None)."""
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(s["started"]))
    lines = [
        "# Experiment: RL vs RL-IL vs REF",
        "",
        f"Run {when}, {s['wall_time_s'] / 60:.1f} min, env `{s['env']['id']}` "
        f"(kwargs {json.dumps(s['env']['kwargs'])}). Evaluation: each method's representative "
        "run (final training success closest to the method's median), deterministic actions, "
        "dense shaping off, on held-out seeds (fresh fills).",
        "",
        "```bash",
        s["command"] or "(run from Python)",
        "```",
        "",
        "## Result beside the paper",
        "",
        *_result_table(s),
        "",
        "Final training reward: mean over the last 10 % of each run's curve, then mean (SD) over "
        "runs. Success, episode length and return: the representative run's deployed policy on "
        "the test episodes; first 51 scenes: the same on the paper's N; grasp duration: "
        "steps × control period over the successful ones. Paper: 10 runs of 3e7 steps, N = 51.",
        "",
        *_headline(s),
        *deployed_sections(s, out),
        "## Success rates and p-values (representative runs)",
        "",
        "![success rates](success_rates.png)",
        "",
        "| comparison | two-sided Fisher exact p |",
        "|---|---|",
        *[f"| {k} | {v:.4f} |" for k, v in s["p_values"].items()],
        "",
        "## Training curves",
        "",
        *[f"![{CURVES[k][1]}]({CURVES[k][0]})" for k in CURVES],
        "",
        *(_speed_table(speed) if speed else []),
        "## Runs",
        "",
        "| method | seed | final success | final reward | final length | wall time | steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for m, runs in s["runs"].items():
        for r in runs:
            mark = " (representative)" if r["seed"] == s["representative"][m] else ""
            lines.append(
                f"| {_name(m)} | {r['seed']}{mark} | {_pct(r['final_success'])} | "
                f"{_num(r['final_reward'])} | {_num(r['final_length'], 1)} | "
                f"{_num(r['wall_time_s'], 0)} s | {_num(r['fps'], 0)} |"
            )
    lines += ["", *_collection(s), "## Seeds", "", "| range | use |", "|---|---|"]
    uses = {
        "train": "training envs: run seed k seeds its envs k, k+1, ... (the config's fill pool)",
        "demos": "random-scene demos (fresh fills)",
        "fault_search": "RL fault search (fresh fills)",
        "eval": "test: every evaluation in this report (fresh fills)",
        "validation": "validation: which checkpoint each run deploys (fresh fills)",
    }
    for kind, (a, b) in s["seed_ranges"].items():
        lines.append(f"| [{a}, {b}) | {uses.get(kind, kind)} |")
    lines += ["", "## Notes", ""]
    lines += [f"- {n}" for n in s["notes"]] or ["- none"]
    lines += ["", "## Configs as run", ""]
    for m in s["configs"]:
        path = out / s["configs"][m]
        text = path.read_text() if path.exists() else "(missing)"
        lines += [f"<details><summary>{m}.yaml</summary>", "", "```yaml", text.rstrip(), "```",
                  "", "</details>", ""]  # fmt: skip
    return "\n".join(lines) + "\n"


def top_budget(s: dict[str, Any]) -> dict[str, Any]:
    """The summary with `runs` cut to each method's largest budget (the classic sections);
    every budget's runs stay in `all_runs` for the deployed sections."""
    top = {m: max((r.get("budget") or 0) for r in rs) for m, rs in s["runs"].items() if rs}
    cut = {
        m: [r for r in rs if (r.get("budget") or 0) == top.get(m)] for m, rs in s["runs"].items()
    }
    return s | {"runs": cut, "all_runs": s["runs"]}


def write_report(out: str | Path) -> Path:
    """Write `report.md` and the plots into `out`; returns the report's path."""
    out = Path(out)
    s = top_budget(json.loads((out / "experiment.json").read_text()))
    curves = {
        m: [json.loads((out / r["run_dir"] / "metrics.json").read_text()) for r in s["runs"][m]]
        for m in s["methods"]
    }
    for key, (name, _) in CURVES.items():
        plot_curves(curves, key, out / name)
    plot_success(s["evaluation"], out / "success_rates.png")
    path = out / "report.md"
    path.write_text(render(s, out, learning_speed(curves)))
    return path


if __name__ == "__main__":
    if len(sys.argv) != 2 or not (Path(sys.argv[1]) / "experiment.json").is_file():
        print(
            "error: usage: python -m trainer.report OUT  (OUT: an experiment folder with "
            "experiment.json)",
            file=sys.stderr,
        )
        sys.exit(2)  # usage (the house convention: demos_store.cli_exit)
    print(write_report(sys.argv[1]))
