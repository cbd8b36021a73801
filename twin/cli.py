"""`avstudio twin ...`: run the scripted demonstrator, inspect parts and scenes."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from demos_store.cli_exit import fail  # the house CLI failure (stdlib + typer only)

app = typer.Typer(help="The MuJoCo bin-picking twin.", no_args_is_help=True)
console = Console()


def make_env(parts: str | None, part_files: list[str] | None, **options):
    """An env for CLI use; ``part_files`` are ``name=path[:unit]`` user parts added to ``parts``."""
    from twin import BinPickingEnv
    from twin.parts import load_part_file
    from twin.scene import parse_parts

    slots: list = list(parse_parts(parts)) if parts else []
    for item in part_files or []:
        name, sep, rest = item.partition("=")
        if not sep:
            raise ValueError(f"--part-file takes name=path[:unit][*count], got {item!r}")
        rest, _, count = rest.partition("*")
        path, _, unit = rest.partition(":") if rest.count(":") == 1 else (rest, "", "")
        spec = load_part_file(path, name, unit=unit or "m")
        slots += [spec] * (int(count) if count else 1)
    if slots:
        options["parts"] = tuple(slots)
    return BinPickingEnv(**options)


@app.command()
def demo(
    episodes: Annotated[int, typer.Option(min=1, help="Episodes to run.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the first episode (then +1 each).")] = 0,
    parts: Annotated[
        str | None, typer.Option(help='Part slots, e.g. "shifting_rod:8,l_bracket:2".')
    ] = None,
    part_file: Annotated[
        list[str] | None, typer.Option(help="User part: name=path.stl[:unit][*count].")
    ] = None,
    noise: Annotated[float, typer.Option(min=0.0, help="Demonstrator action noise SD.")] = 0.12,
    action_mode: Annotated[str, typer.Option(help="full or single_axis.")] = "full",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Run the scripted demonstrator and print success rate, episode length and grasp duration."""
    from twin.demonstrator import DemonstratorConfig, ScriptedDemonstrator
    from twin.rollout import record

    try:
        env = make_env(parts, part_file, action_mode=action_mode)
        demonstrator = ScriptedDemonstrator(env, DemonstratorConfig(noise=noise), seed=seed)
    except (ValueError, OSError) as exc:
        fail(exc)
    results = []
    started = time.perf_counter()
    with Progress(
        TextColumn("demonstrator"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=as_json,
        transient=True,
    ) as progress:
        task = progress.add_task("episodes", total=episodes)
        for i in range(episodes):
            rollout = record(env, demonstrator.act, seed=seed + i, on_reset=demonstrator.reset)
            results.append(rollout)
            progress.advance(task)
    wall = time.perf_counter() - started
    summary = _summarise(results, wall)
    if as_json:
        typer.echo(json.dumps(summary))
        return
    table = Table(
        title=f"Scripted demonstrator, {episodes} episodes (seeds {seed}..{seed + episodes - 1})"
    )
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("success rate", f"{summary['success_rate']:.1%}")
    table.add_row("mean episode length", f"{summary['mean_length']:.1f} steps")
    table.add_row("mean grasp duration (successes)", f"{summary['grasp_duration_s']:.2f} s")
    table.add_row("mean return", f"{summary['mean_return']:.3f}")
    for kind, count in summary["failures"].items():
        table.add_row(f"failures: {kind}", str(count))
    table.add_row("wall time", f"{wall:.1f} s")
    console.print(table)


def _summarise(results, wall: float) -> dict:
    lengths = np.array([r.length for r in results])
    success = np.array([r.success for r in results])
    durations = [r.grasp_duration for r in results if r.success]
    failures = Counter(
        r.collision or ("timeout" if r.truncations[-1] else "other")
        for r in results
        if not r.success
    )
    return {
        "episodes": len(results),
        "success_rate": float(success.mean()),
        "mean_length": float(lengths.mean()),
        "grasp_duration_s": float(np.mean(durations)) if durations else float("nan"),
        "mean_return": float(np.mean([r.episode_return for r in results])),
        "failures": dict(failures),
        "wall_s": wall,
    }


@app.command("parts")
def list_parts(as_json: Annotated[bool, typer.Option("--json")] = False) -> None:
    """List the built-in parts and their grasp areas."""
    from twin.parts import BUILTIN_PARTS

    rows = []
    for name, make in BUILTIN_PARTS.items():
        spec = make()
        g = spec.grasp
        extent = np.ptp(spec.mesh().vertices, axis=0)
        rows.append(
            {
                "name": name,
                "extent_mm": [round(float(v) * 1000, 1) for v in extent],
                "pieces": len(spec.pieces),
                "grasp_center_mm": [v * 1000 for v in g.center],
                "grasp_half_length_mm": g.half_length * 1000,
                "grasp_free_axis": g.free_axis,
                "position_tolerance_mm": g.position_tolerance * 1000,
                "angle_tolerance_deg": float(np.degrees(g.angle_tolerance)),
            }
        )
    if as_json:
        typer.echo(json.dumps(rows))
        return
    table = Table(title="Built-in parts")
    for col in ("name", "size (mm)", "pieces", "grasp band ± (mm)", "free axis", "tolerances"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["name"],
            " × ".join(f"{v:g}" for v in r["extent_mm"]),
            str(r["pieces"]),
            f"{r['grasp_half_length_mm']:g}",
            str(r["grasp_free_axis"]),
            f"{r['position_tolerance_mm']:g} mm, {r['angle_tolerance_deg']:g}°",
        )
    console.print(table)


@app.command("check-part")
def check_part(
    path: Annotated[Path, typer.Argument(help="STL, OBJ or PLY file of the part.")],
    unit: Annotated[str, typer.Option(help="Unit of the file's coordinates: m, cm, mm, in.")] = "m",
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Load a user part, split it into convex pieces and try it in a scene."""
    from twin.parts import load_part_file
    from twin.scene import Scene, SceneConfig

    try:
        spec = load_part_file(path, unit=unit)
        Scene(SceneConfig(parts=(spec,) * 3))
    except ValueError as exc:
        fail(exc)
    extent = np.ptp(spec.mesh().vertices, axis=0)
    result = {
        "name": spec.name,
        "pieces": len(spec.pieces),
        "extent_mm": [round(float(v) * 1000, 1) for v in extent],
    }
    if as_json:
        typer.echo(json.dumps(result))
    else:
        console.print(
            f"{spec.name}: {result['pieces']} convex piece(s), "
            f"{' × '.join(map(str, result['extent_mm']))} mm; builds into a scene"
        )
