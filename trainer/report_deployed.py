"""The report's sections on deployed policies: pooled test success per method and budget, the
reference controllers beside them, seed-level tests, steps to X %, validation curves.

Everything is read from `experiment.json` (each run's `test` summaries and `validation`
points, the `references`), so `python -m trainer.report OUT` rewrites it without rerunning.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from trainer.evaluate import fisher_p_value
from trainer.stats import compare, pooled, steps_to

LEVELS = (0.5, 0.8, 0.9)  # validation success levels whose arrival is timed
LINE_UP = "line-up"
NAMES = {"rl": "RL (PPO)", "rl_il": "RL-IL", "ref": "REF"}
COLOURS = {"rl": "tab:blue", "rl_il": "tab:orange", "ref": "tab:green"}
PAPER_SUCCESS = {"rl": 0.7661, "rl_il": 0.8245, "ref": 0.8438}  # Blank et al., N = 51


def _pct(x: float | None) -> str:
    return "—" if x is None or x != x else f"{100 * x:.1f} %"


def _p(x: float | None) -> str:
    return "—" if x is None else f"{x:.2g}" if x < 0.001 else f"{x:.4f}"


def _scored(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in runs if r.get("test")]


def _counts(runs: list[dict[str, Any]], which: str) -> list[tuple[int, int]]:
    return [(r["test"][which]["successes"], r["test"][which]["n_episodes"]) for r in runs]


def by_budget(s: dict[str, Any]) -> dict[int, dict[str, list[dict[str, Any]]]]:
    """{budget: {method: scored runs}} for the report's methods."""
    out: dict[int, dict[str, list[dict[str, Any]]]] = {}
    runs = s.get("all_runs", s["runs"])
    for m in s["methods"]:
        for r in _scored(runs.get(m, [])):
            out.setdefault(int(r["budget"]), {}).setdefault(m, []).append(r)
    return dict(sorted(out.items()))


def pooled_rows(s: dict[str, Any]) -> list[str]:
    """One line per method and budget: deployed and final pooled test success (the CLI's)."""
    lines = []
    for budget, methods in by_budget(s).items():
        for m, runs in methods.items():
            d, f = pooled(_counts(runs, "deployed")), pooled(_counts(runs, "final"))
            lines.append(
                f"{m} @ {budget}: deployed {_pct(d['success_rate'])} "
                f"({d['successes']}/{d['n']}), final {_pct(f['success_rate'])} "
                f"({f['successes']}/{f['n']}) over {len(runs)} runs"
            )
    for name, ev in (s.get("references") or {}).items():
        lines.append(f"{name}: {_pct(ev['success_rate'])} ({ev['successes']}/{ev['n_episodes']})")
    return lines


def _line_up_verdict(deployed: dict[str, Any], ref: dict[str, Any] | None) -> str:
    if ref is None:
        return "—"
    p = fisher_p_value(deployed["successes"], deployed["n"], ref["successes"], ref["n_episodes"])
    beats = deployed["success_rate"] > ref["success_rate"] and p < 0.05
    return f"{'yes' if beats else 'no'} (p = {_p(p)})"


def _budget_table(
    budget: int, methods: dict[str, list[dict[str, Any]]], refs: dict[str, Any]
) -> list[str]:
    rl = methods.get("rl")
    lines = [
        f"### {budget:,} env steps per run",
        "",
        "| method | runs | deployed: success, pooled [Wilson 95 %] | final | per seed (deployed) "
        "| vs RL: Fisher p (pooled) | Mann–Whitney p (seeds) | bootstrap 95 % of the "
        "difference (seeds) | beats line-up | paper (N = 51) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, runs in methods.items():
        d, f = pooled(_counts(runs, "deployed")), pooled(_counts(runs, "final"))
        seeds = ", ".join(_pct(k / n) for k, n in _counts(runs, "deployed"))
        vs = (
            compare(_counts(runs, "deployed"), _counts(rl, "deployed"))
            if rl and m != "rl"
            else None
        )
        ci = vs["bootstrap_95"] if vs else None
        lo, hi = d["wilson_95"]
        lines.append(
            f"| {NAMES.get(m, m)} | {len(runs)} | {_pct(d['success_rate'])} "
            f"({d['successes']}/{d['n']}) [{_pct(lo)}, {_pct(hi)}] | "
            f"{_pct(f['success_rate'])} ({f['successes']}/{f['n']}) | {seeds} | "
            f"{_p(vs['fisher_p'] if vs else None)} | "
            f"{_p(vs['mann_whitney_p'] if vs else None)} | "
            f"{'—' if not ci else f'{100 * ci[0]:+.1f} to {100 * ci[1]:+.1f} points'} | "
            f"{_line_up_verdict(d, refs.get(LINE_UP))} | {_pct(PAPER_SUCCESS.get(m))} |"
        )
    for name, ev in refs.items():
        lo, hi = ev["wilson_95"]
        lines.append(
            f"| {name} (reference) | — | {_pct(ev['success_rate'])} "
            f"({ev['successes']}/{ev['n_episodes']}) [{_pct(lo)}, {_pct(hi)}] | — | — | — | — "
            "| — | — | — |"
        )
    return [*lines, ""]


def _verdicts(top: dict[str, list[dict[str, Any]]], refs: dict[str, Any]) -> list[str]:
    ref = refs.get(LINE_UP)
    if ref is None:
        return ["- No line-up controller row (not a twin env, or `--no-references`).", ""]
    lines = []
    for m, runs in top.items():
        d = pooled(_counts(runs, "deployed"))
        verdict = _line_up_verdict(d, ref)
        word = "beats" if verdict.startswith("yes") else "does **not** beat"
        p_text = verdict[verdict.find("(") :]
        lines.append(
            f"- {NAMES.get(m, m)} {word} the line-up controller: deployed "
            f"{_pct(d['success_rate'])} vs {_pct(ref['success_rate'])} {p_text}"
        )
    return [*lines, ""]


def _speed(top: dict[str, list[dict[str, Any]]]) -> list[str]:
    levels = [f"{100 * lv:.0f} %" for lv in LEVELS]
    lines = [
        "Env steps until a run's validation success first reaches each level (per seed, the "
        "median over seeds in bold; never: not within the run).",
        "",
        "| method | " + " | ".join(levels) + " |",
        "|---|" + "---|" * len(levels),
    ]
    for m, runs in top.items():
        cells = []
        for lv in LEVELS:
            hits = [steps_to(r.get("validation") or [], lv) for r in runs]
            reached = [h for h in hits if h is not None]
            median = (
                f"**{np.median(reached) / 1000:.0f}k**" if len(reached) == len(hits) else "**—**"
            )
            each = ", ".join("never" if h is None else f"{h / 1000:.0f}k" for h in hits)
            cells.append(f"{median} ({each})")
        lines.append(f"| {NAMES.get(m, m)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _mean_curve(runs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray] | None:
    curves = [r["validation"] for r in runs if r.get("validation")]
    if not curves:
        return None
    grid = np.array(sorted({p["timesteps"] for c in curves for p in c}), float)
    values = [
        np.interp(grid, [p["timesteps"] for p in c], [p["success_rate"] for p in c]) for c in curves
    ]
    return grid, np.mean(values, axis=0)


def _drops(top: dict[str, list[dict[str, Any]]]):
    """(method, switch label, step, level at the switch, largest fall below it after)."""
    for m, runs in top.items():
        curve = _mean_curve(runs)
        if curve is None:
            continue
        steps, mean = curve
        for label, key in (("BC end", "bc_steps"), ("dense end", "dense_until")):
            switch = runs[0].get(key)
            if not switch or switch >= steps[-1] or switch < steps[0]:
                continue
            before = mean[steps <= switch][-1]
            yield m, label, switch, before, before - mean[steps > switch].min()


def _forgetting(top: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Largest fall of the mean validation curve after each schedule switch below its level
    at the switch (the issue's ≤ 5 points)."""
    lines = []
    for m, label, switch, before, drop in _drops(top):
        lines.append(
            f"- {NAMES.get(m, m)}, after {label} ({switch / 1000:.0f}k): validation "
            f"{_pct(before)} at the switch, at most {100 * max(drop, 0):.1f} points below "
            f"it later ({'within' if drop <= 0.05 else 'beyond'} the 5-point limit)"
        )
    return [*(lines or ["- no schedule switch inside a validated run"]), ""]


def _median_steps(runs: list[dict[str, Any]], level: float) -> float | None:
    hits = [steps_to(r.get("validation") or [], level) for r in runs]
    reached = [h for h in hits if h is not None]
    return None if not hits or len(reached) < len(hits) else float(np.median(reached))


def _targets(budgets: dict[int, dict[str, list[dict[str, Any]]]], refs: dict[str, Any]) -> list:
    """Issue 14's targets, each met or not with its figure (or not measured here)."""

    def rate(methods: dict, m: str) -> dict[str, Any] | None:
        return pooled(_counts(methods[m], "deployed")) if m in methods else None

    within = [b for b in budgets if b <= 1_000_000]
    lines = []
    line_up = refs.get(LINE_UP)
    if within:
        methods = budgets[max(within)]
        for m, goal in (("ref", 0.97), ("rl_il", 0.95)):
            d = rate(methods, m)
            if d is None:
                continue
            above = (
                ""
                if m != "ref"
                else (f" and above line-up: {_line_up_verdict(d, line_up)}" if line_up else "")
            )
            met = "yes" if d["success_rate"] >= goal else "no"
            lines.append(f"- {NAMES[m]} deployed at {max(within):,} steps ≥ {100 * goal:.0f} %: "
                         f"{met} ({_pct(d['success_rate'])}){above}")  # fmt: skip
    if 200_000 in budgets:
        methods = budgets[200_000]
        for m, goal in (("ref", 0.90), ("rl_il", 0.85)):
            d = rate(methods, m)
            if d is None or "rl" not in methods:
                continue
            vs = compare(_counts(methods[m], "deployed"), _counts(methods["rl"], "deployed"))
            ok = d["success_rate"] >= goal and vs["difference"] > 0
            ok = ok and vs["fisher_p"] < 0.01 and (vs["mann_whitney_p"] or 1.0) < 0.01
            lines.append(
                f"- {NAMES[m]} at 200,000 steps ≥ {100 * goal:.0f} % and above RL with p < 0.01 "
                f"(pooled and seed-level): {'yes' if ok else 'no'} ({_pct(d['success_rate'])}, "
                f"Fisher p = {_p(vs['fisher_p'])}, Mann–Whitney p = {_p(vs['mann_whitney_p'])})"
            )
    top = budgets[max(budgets)]
    if "ref" in top and "rl" in top:
        ref, rl = _median_steps(top["ref"], 0.9), _median_steps(top["rl"], 0.9)
        fast = ref is not None and (rl is None or ref <= rl / 3)
        lines.append(
            f"- REF's median env steps to 90 % validation success ≤ 1/3 of RL's: "
            f"{'yes' if fast else 'no'} (REF {'never' if ref is None else f'{ref:,.0f}'}, "
            f"RL {'never' if rl is None else f'{rl:,.0f}'})"
        )
    worst = max((drop for *_, drop in _drops(top)), default=None)
    if worst is not None:
        verdict = "yes" if worst <= 0.05 else "no"
        lines.append(
            f"- no fall > 5 points after a schedule switch: {verdict} "
            f"(largest {100 * max(worst, 0):.1f})"
        )
    return ["### Issue 14's targets", "", *(lines or ["- none measured by this run"]), ""]


def plot_validation(top: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Mean validation success over seeds per method, schedule switches marked."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for m, runs in top.items():
        curve = _mean_curve(runs)
        if curve is None:
            continue
        colour = COLOURS.get(m)
        ax.plot(*curve, color=colour, label=f"{NAMES.get(m, m)} ({len(runs)} runs)")
        for r in runs:
            pts = r.get("validation") or []
            ax.plot([p["timesteps"] for p in pts], [p["success_rate"] for p in pts],
                    color=colour, alpha=0.2, lw=0.8)  # fmt: skip
        if runs[0].get("bc_steps"):
            ax.axvline(runs[0]["bc_steps"], color=colour, ls="--", lw=1, label=f"BC ends ({m})")
    dense = next((rs[0].get("dense_until") for rs in top.values() if rs), None)
    if dense:
        ax.axvline(dense, color="grey", ls=":", lw=1, label="dense shaping off")
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation success (deterministic)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def deployed_sections(s: dict[str, Any], out: Path) -> list[str]:
    """The markdown sections (and `validation_curves.png`) on the deployed policies."""
    budgets = by_budget(s)
    if not budgets:
        return []
    refs = s.get("references") or {}
    top = budgets[max(budgets)]
    plot_validation(top, out / "validation_curves.png")
    n = next(iter(next(iter(top.values()))))["test"]["deployed"]["n_episodes"]
    lines = [
        "## Deployed policies on the test scenes",
        "",
        f"Every run's **deployed** policy (its best validation checkpoint, ties to the earlier) "
        f"and its **final** policy, each on the same {n} fresh-fill test scenes, pooled over "
        "the method's runs; the reference controllers on those scenes. Fisher: two-sided, "
        "pooled episodes against RL's. Mann–Whitney and the bootstrap: over the per-seed "
        "rates. Beats line-up: higher pooled success with Fisher p < 0.05 (the scenes repeat "
        "across seeds, so the pooled test counts them more than once).",
        "",
    ]
    for budget, methods in budgets.items():
        lines += _budget_table(budget, methods, refs)
    lines += [
        *_targets(budgets, refs),
        "### Against the line-up controller",
        "",
        *_verdicts(top, refs),
        "### Steps to X % (validation)",
        "",
        *_speed(top),
        "### Validation curves",
        "",
        "![validation curves](validation_curves.png)",
        "",
        *_forgetting(top),
    ]
    return lines
