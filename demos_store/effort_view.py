"""``avstudio demos effort``'s tables: the effort report as a person reads it (rich)."""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.table import Table

from demos_store.effort_versions import EffortReport


def duration(seconds: float | None) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``; ``-`` for None."""
    if seconds is None:
        return "-"
    s = round(seconds)
    if s < 60:
        return f"{seconds:.1f} s" if 0 < seconds < 10 else f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def rate(value: float | None, suffix: str = "") -> str:
    return "-" if value is None else f"{value * 100:+.1f} pp{suffix}"


def _number(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def operators_table(report: EffortReport) -> Table:
    table = Table(title=f"Human effort per operator ({len(report.operators)})")
    for column in (
        "operator", "recorded", "accepted", "rejected", "pending", "teleop", "claims",
        "claim→accept", "faults cleared", "human time", "accepted / h",
    ):  # fmt: skip
        table.add_column(column, justify="left" if column == "operator" else "right")
    for o in report.operators:
        table.add_row(
            o.operator or "(none)", str(o.demos_recorded), str(o.demos_accepted),
            str(o.demos_rejected), str(o.demos_pending), duration(o.teleop_s),
            f"{o.fault_claims} · {duration(o.claim_s)}" if o.fault_claims else "-",
            duration(o.claim_to_accept_s) if o.fault_claims else "-",
            str(o.faults_cleared), duration(o.human_s), _number(o.accepted_per_hour),
        )  # fmt: skip
    return table


def versions_table(report: EffortReport) -> Table:
    table = Table(
        title=f"Success gained per human hour, per policy version ({len(report.versions)})"
    )
    for column in (
        "version", "demos", "human time", "new", "success", "baseline", "gain", "gain / h",
        "gain / new h",
    ):  # fmt: skip
        table.add_column(column, justify="left" if column in ("version", "baseline") else "right")
    for v in report.versions:
        success = "-" if v.success_rate is None else f"{v.success_rate * 100:.1f} %"
        table.add_row(
            v.version, str(v.demos), duration(v.human_s),
            f"{v.new_demos} · {duration(v.new_human_s)}",
            f"{success} ({v.inference_episodes})", v.baseline_version or "-",
            rate(v.success_gain), rate(v.gain_per_human_hour, "/h"),
            rate(v.gain_per_new_human_hour, "/h"),
        )  # fmt: skip
    return table


def render(report: EffortReport, console: Console, *, versions_known: bool) -> None:
    console.print(operators_table(report))
    if report.versions:
        console.print(versions_table(report))
    elif not versions_known:
        console.print("policy versions: run as `avstudio demos effort` to see them")
    else:
        console.print("policy versions: none in this data directory yet")
    timing: dict[str, Any] = {}
    for o in report.operators:
        for key, n in o.timing.items():
            timing[key] = timing.get(key, 0) + n
    console.print(
        "demos timed by: "
        + ", ".join(f"{k} {n}" for k, n in timing.items())
        + " (recording = the recorder's clock; wall_time / steps = older episodes' fallbacks, "
        "docs/server.md)"
    )
