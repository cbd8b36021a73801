"""`avstudio perceive`: detect known parts in a point cloud or depth image and print their poses."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from demos_store.cli_exit import RUNTIME, fail  # the house CLI failure (stdlib + typer only)
from twin.perception.errors import PerceptionError

console = Console()


def _parse_model(item: str) -> tuple[str, object]:
    """``NAME`` (built-in), ``NAME=FILE`` or ``NAME=FILE:UNIT``."""
    name, sep, rest = item.partition("=")
    name = name.strip()
    if not name:
        raise PerceptionError(f"--model takes NAME or NAME=FILE[:unit], got {item!r}")
    if not sep:
        return name, None
    path, colon, unit = rest.rpartition(":")
    if colon and unit in ("m", "cm", "mm", "in"):
        return name, (path, unit)
    return name, rest


def make_estimator(bin_mode: str, bin_model: str | None, *, color: bool = False, **kwargs):
    """The estimator the CLI options ask for (``--bin-model FILE[:unit]`` read here)."""
    from twin.perception.container import ContainerModel
    from twin.perception.pipeline import make_estimator as pipeline_estimator

    container = None
    if bin_model:
        path, _, unit = bin_model.rpartition(":")
        path, unit = (path, unit) if unit in ("m", "cm", "mm", "in") else (bin_model, "m")
        container = ContainerModel.from_file(path, unit)
    return pipeline_estimator(bin_mode, container, color=color, **kwargs)


def perceive_command(
    ctx: typer.Context,
    cloud: Annotated[
        str | None, typer.Option(help="Point cloud file (PLY/PCD/XYZ), camera frame.")
    ] = None,
    depth: Annotated[str | None, typer.Option(help="16-bit depth PNG.")] = None,
    depth_scale: Annotated[
        float | None, typer.Option(help="Metres per depth PNG unit (0.001 for mm).")
    ] = None,
    intrinsics: Annotated[
        str | None, typer.Option(help="Pinhole intrinsics fx,fy,cx,cy in pixels.")
    ] = None,
    model: Annotated[
        list[str] | None,
        typer.Option(
            help="Part model NAME=FILE[:unit] (STL/OBJ/PLY), or a built-in NAME "
            "(shifting_rod, flange_disc, l_bracket). Repeat for several. Default: built-ins."
        ),
    ] = None,
    units: Annotated[str, typer.Option(help="Unit of the cloud file: m, cm, mm, in.")] = "m",
    drop_invalid: Annotated[
        bool, typer.Option("--drop-invalid", help="Drop NaN/inf points of the cloud.")
    ] = False,
    min_confidence: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Report parts at least this confident.")
    ] = 0.35,
    bin_mode: Annotated[
        str,
        typer.Option(
            "--bin",
            help="Unknown container: auto (found from its walls), planes (remove large planes: "
            "the old path), none.",
        ),
    ] = "auto",
    bin_model: Annotated[
        str | None,
        typer.Option(help="Container mesh FILE[:unit] (frame: inner floor centre, z up)."),
    ] = None,
    roi: Annotated[
        str | None,
        typer.Option(help="Crop: pixels u0,v0,u1,v1 or a camera-frame box x0,y0,z0,x1,y1,z1 (m)."),
    ] = None,
    color: Annotated[
        str | None, typer.Option(help="Colour PNG aligned with --depth (splits touching parts).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    studio: Annotated[
        str | None,
        typer.Option(
            help="A running studio's URL (http://host:8000): it perceives the scan with its "
            "models built once; --model/--bin-model FILEs are in its <data-dir>/models/."
        ),
    ] = None,
    token: Annotated[
        str | None,
        typer.Option(envvar="AVSTUDIO_TOKEN", help="The studio's token (--studio)."),
    ] = None,
    data_dir: Annotated[
        Path,
        typer.Option(envvar="AVSTUDIO_DATA", help="The studio's data folder: its token file."),
    ] = Path("data"),
) -> None:
    """Detect known parts and print class, confidence and pose (model → camera frame).

    Give either --cloud FILE or --depth PNG --depth-scale S --intrinsics fx,fy,cx,cy. The bin
    is found and removed from the scan itself (floor, walls and rims as large planes).
    `perceive eval --bop DIR` scores the estimator on a BOP-format dataset. With --studio URL
    a running `avstudio serve` does the work (POST /api/perceive) and this prints its answer.
    """
    if ctx.invoked_subcommand is not None:
        return
    if studio is not None:
        options = {
            "depth_scale": depth_scale,
            "intrinsics": intrinsics,
            "units": units,
            "drop_invalid": drop_invalid,
            "min_confidence": min_confidence,
            "bin": bin_mode,
            "bin_model": bin_model,
            "roi": roi,
        }
        _perceive_on_studio(studio, token, data_dir, cloud, depth, color, model, options, as_json)
        return
    from twin.perception.generate import load_observation
    from twin.perception.pipeline import perceive, resolve_models

    try:
        models = dict(_parse_model(m) for m in model) if model else None
        observation = load_observation(
            cloud=cloud,
            depth=depth,
            depth_scale=depth_scale,
            intrinsics=intrinsics,
            units=units,
            drop_invalid=drop_invalid,
            roi=roi,
            color=color,
        )
        part_models = resolve_models(models, default=("shifting_rod", "flange_disc", "l_bracket"))
        estimator = make_estimator(
            bin_mode,
            bin_model,
            color=observation.color is not None,
            min_confidence=min_confidence,
        )
        result = perceive(observation, part_models, estimator)
    except (PerceptionError, OSError) as exc:
        fail(exc)
    out = {
        "n_points": result.n_points,
        "timings_s": {k: round(v, 4) for k, v in result.timings.items()},
        "parts": [e.to_dict() for e in result.estimates],
    }
    rows = [(e.name, e.confidence, e.rotation, e.translation) for e in result.estimates]
    _print_result(out, rows, result.total_time, as_json)


def _print_result(out: dict, rows: list, total_s: float, as_json: bool) -> None:
    """The `--json` object or the table; one printer for the local and the --studio path."""
    if as_json:
        typer.echo(json.dumps(out))
        return
    if not rows:
        console.print(f"no known part found in {out['n_points']} points")
        return
    table = Table(title=f"{len(rows)} parts ({total_s:.2f} s)")
    for col in ("class", "confidence", "rotation (model → camera)", "translation (m)"):
        table.add_column(col)
    for name, confidence, rotation, translation in rows:
        rot = "\n".join(" ".join(f"{v:+.4f}" for v in row) for row in np.asarray(rotation))
        table.add_row(
            name,
            f"{confidence:.2f}",
            rot,
            " ".join(f"{v:+.4f}" for v in np.asarray(translation)),
        )
    console.print(table)


def _perceive_on_studio(url, token, data_dir, cloud, depth, color, model, options, as_json):
    """``--studio URL``: the scan's estimates from a running studio (stdlib HTTP only)."""
    from twin.perception.studio_client import (
        StudioUnreachable,
        model_fields,
        perceive_remote,
        studio_token,
    )

    try:
        form = {**options, "model": model_fields(model)}
        reply = perceive_remote(
            url, studio_token(token, data_dir), cloud=cloud, depth=depth, color=color, form=form
        )
        parts = reply["parts"]
        out = {"n_points": reply["n_points"], "timings_s": reply["timings_s"], "parts": parts}
        rows = [(p["class"], p["confidence"], p["rotation"], p["translation"]) for p in parts]
        total = float(reply.get("total_s", sum(reply["timings_s"].values())))
    except PerceptionError as exc:
        fail(exc)
    except StudioUnreachable as exc:
        fail(exc, RUNTIME)
    except (KeyError, TypeError, ValueError) as exc:
        fail(f"the studio at {url} sent an answer this CLI cannot read ({exc})", RUNTIME)
    _print_result(out, rows, total, as_json)


def eval_command(
    bop: Annotated[str, typer.Option(help="BOP dataset folder (or one split folder of it).")],
    split: Annotated[str | None, typer.Option(help="Split folder (default: test, val...).")] = None,
    models_dir: Annotated[
        str | None, typer.Option(help="Models folder (default: DIR/models or ../models).")
    ] = None,
    min_visib: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Instances at least this visible count.")
    ] = 0.5,
    limit: Annotated[int | None, typer.Option(min=1, help="Score the first N images only.")] = None,
    bin_mode: Annotated[str, typer.Option("--bin", help="auto, planes or none.")] = "auto",
    bin_model: Annotated[str | None, typer.Option(help="Container mesh FILE[:unit].")] = None,
    use_color: Annotated[
        bool, typer.Option("--color/--no-color", help="Use the rgb/ images when present.")
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Score the estimator on a BOP dataset: recall and precision of visible instances,
    rotation-strict recall (MSSD under the model's symmetries), ADD-S/MSSD, time per scene."""
    from twin.perception.evaluate import EvalConfig, evaluate_bop

    try:
        report = evaluate_bop(
            bop,
            make_estimator(bin_mode, bin_model),
            color_estimator=make_estimator(bin_mode, bin_model, color=True) if use_color else None,
            split=split,
            models_dir=models_dir,
            config=EvalConfig(min_visib=min_visib, limit=limit),
        )
    except (PerceptionError, OSError) as exc:
        fail(exc)
    if as_json:
        typer.echo(json.dumps(report))
        return
    table = Table(title=f"{report['images']} images, {report['visible']} visible instances")
    for col in ("class", "visible", "recall", "rot-strict", "ADD-S mm", "MSSD mm"):
        table.add_column(col)
    for cls, b in {**report["per_class"], "all": report}.items():
        table.add_row(
            cls,
            str(b["visible"]),
            f"{b['recall']}",
            f"{b['rotation_strict_recall']}",
            f"{b['add_s_mm_median']}",
            f"{b['mssd_mm_median']}",
        )
    console.print(table)
    t = report["time_s"]
    console.print(
        f"precision {report['precision']} ({report['true_positives']} of {report['estimates']}"
        f" estimates); time per scene mean {t['mean']} s, median {t['median']} s, max {t['max']} s"
    )


perceive_app = typer.Typer(
    help="Detect known parts in a scan (and score the estimator on BOP datasets).",
    add_completion=False,
)
perceive_app.callback(invoke_without_command=True)(perceive_command)
perceive_app.command("eval")(eval_command)
