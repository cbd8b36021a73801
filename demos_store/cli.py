"""``avstudio demos ...`` and ``avstudio faults ...``: review and export from the shell.

Every command takes ``--data DIR`` (env ``AVSTUDIO_DATA``, default ``data``) and ``--json``
for machine-readable output. Errors print one line saying what to do (`demos_store.cli_exit`):
exit 2 for a bad argument, id, selection or data directory, 1 for damage, a read-only medium
or an OS failure. `list`, `show` and `export` open the store read-only (a backup or a
read-only mount works, and nothing is written); `check` repairs where it can write and only
reports where it cannot.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from demos_store.cli_exit import RUNTIME, USAGE, fail
from demos_store.datasets import parse_selection
from demos_store.errors import BlobError, ReadOnlyStoreError, StoreError
from demos_store.records import EpisodeFilter
from demos_store.store import DemoStore

demos_app = typer.Typer(
    help="Recorded episodes: list, inspect, review, export.", no_args_is_help=True
)
faults_app = typer.Typer(
    help="The fault queue: failed grasps awaiting demos.", no_args_is_help=True
)

DataDir = Annotated[
    Path, typer.Option("--data", envvar="AVSTUDIO_DATA", help="Store data directory.")
]
AsJson = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]
_console = Console()


@contextmanager
def _open(data: Path, as_json: bool, read_only: bool | None = False) -> Iterator[DemoStore]:
    """Open the store (``read_only=None``: writable if it can be, else read-only); turn every
    store error into one actionable line (exit code: `_code`)."""
    try:
        store = DemoStore(data, create=False, read_only=bool(read_only))
    except (StoreError, OSError, sqlite3.OperationalError) as exc:
        if read_only is not None or isinstance(exc, StoreError):
            fail(f"cannot open the store: {exc}", _code(exc), as_json=as_json)
        try:  # not writable (a backup, a read-only mount): report without repairing
            store = DemoStore(data, read_only=True)
        except (StoreError, OSError, sqlite3.OperationalError) as again:
            fail(f"cannot open the store: {again}", _code(again), as_json=as_json)
    try:
        yield store
    except (StoreError, ValueError) as exc:
        fail(str(exc), _code(exc), as_json=as_json)
    finally:
        store.close()


def _code(exc: Exception) -> int:
    """Damage, a read-only medium and the OS are runtime failures; the rest is the input's."""
    if isinstance(exc, BlobError | ReadOnlyStoreError | OSError | sqlite3.OperationalError):
        return RUNTIME
    return USAGE


def _emit(value: Any, as_json: bool, render: Callable[[Any], None]) -> None:
    if as_json:
        json.dump(value, sys.stdout, indent=1, default=str)
        print()
    else:
        render(value)


def _when(ts: float | None) -> str:
    return datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%d %H:%M:%S") if ts else "-"


def _cell(column: str, value: Any) -> str:
    if column.endswith("_at"):
        return _when(value)
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def _table(rows: list[dict[str, Any]], columns: list[str], title: str) -> None:
    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*[_cell(c, row.get(c)) for c in columns])
    _console.print(table)


@demos_app.command("list")
def demos_list(
    data: DataDir = Path("data"),
    mode: Annotated[str | None, typer.Option(help="vr, av or rollout.")] = None,
    status: Annotated[str | None, typer.Option(help="pending, accepted or rejected.")] = None,
    fault: Annotated[str | None, typer.Option(help="Only demos of this fault.")] = None,
    operator: Annotated[str | None, typer.Option(help="Only this operator's episodes.")] = None,
    limit: Annotated[int, typer.Option(help="At most this many, newest first.")] = 50,
    as_json: AsJson = False,
) -> None:
    """List episodes, newest first."""
    with _open(data, as_json, read_only=True) as store:
        flt = EpisodeFilter(mode=mode, status=status, fault_id=fault, operator=operator)
        rows = [r.as_dict() for r in store.list(flt, limit=limit, newest_first=True)]
    columns = ["id", "mode", "status", "operator", "n_steps", "return", "success", "created_at"]
    _emit(rows, as_json, lambda v: _table(v, columns, f"{len(v)} episodes"))


@demos_app.command("show")
def demos_show(episode_id: str, data: DataDir = Path("data"), as_json: AsJson = False) -> None:
    """Show one episode's metadata and per-array summary."""
    with _open(data, as_json, read_only=True) as store:
        record = store.info(episode_id).as_dict()
        episode = store.get(episode_id)
        arrays = {
            name: {"dtype": str(a.dtype), "shape": list(a.shape)}
            for name, a in episode.arrays().items()
        }
        labels = dict(zip(*np.unique(episode.labels, return_counts=True), strict=True))
        value = {
            "record": record,
            "extra": episode.extra,
            "arrays": arrays,
            "labels": {int(k): int(v) for k, v in labels.items()},
        }

    def render(v: dict[str, Any]) -> None:
        for key, item in v["record"].items():
            _console.print(f"[bold]{key}[/bold]: {_when(item) if key.endswith('_at') else item}")
        _console.print(f"[bold]labels[/bold]: {v['labels']}   [bold]extra[/bold]: {v['extra']}")
        for name, spec in v["arrays"].items():
            _console.print(f"  {name}: {spec['dtype']} {tuple(spec['shape'])}")

    _emit(value, as_json, render)


def _review(episode_id: str, status: str, reviewer: str, note: str | None, data: Path, j: bool):
    with _open(data, j) as store:
        record = store.set_status(episode_id, status, reviewer=reviewer, note=note).as_dict()
    _emit(record, j, lambda r: _console.print(f"{r['id']}: {r['status']} by {r['reviewer']}"))


Reviewer = Annotated[str, typer.Option(help="Who reviewed it (kept with the episode).")]
Note = Annotated[str | None, typer.Option(help="Why, in a sentence.")]


@demos_app.command("accept")
def demos_accept(
    episode_id: str,
    reviewer: Reviewer,
    note: Note = None,
    data: DataDir = Path("data"),
    as_json: AsJson = False,
) -> None:
    """Accept an episode for training (resolves its fault when enough demos are accepted)."""
    _review(episode_id, "accepted", reviewer, note, data, as_json)


@demos_app.command("reject")
def demos_reject(
    episode_id: str,
    reviewer: Reviewer,
    note: Note = None,
    data: DataDir = Path("data"),
    as_json: AsJson = False,
) -> None:
    """Reject an episode: it stays stored but is never selected for training."""
    _review(episode_id, "rejected", reviewer, note, data, as_json)


@demos_app.command("export")
def demos_export(
    out_dir: Annotated[Path, typer.Argument(help="Directory to write the dataset under.")],
    fmt: Annotated[str, typer.Option("--format", help="Only 'minari' for now.")] = "minari",
    select: Annotated[
        str, typer.Option(help="Parts 'LIMIT:key=value,...;...' ('*' = all).")
    ] = "*:status=accepted",
    dataset_id: Annotated[str, typer.Option(help="Minari dataset id.")] = "avstudio/demos-v0",
    data: DataDir = Path("data"),
    as_json: AsJson = False,
) -> None:
    """Export a selection as a Minari dataset (MINARI_DATASETS_PATH=OUT_DIR to load it)."""
    if fmt != "minari":
        fail(f"unknown export format {fmt!r}: use --format minari", as_json=as_json)
    from demos_store.effort_versions import versions_for
    from demos_store.export import export_minari

    with _open(data, as_json, read_only=True) as store:
        summary = export_minari(
            store, out_dir, parts=parse_selection(select), dataset_id=dataset_id,
            versions=versions_for(data),
        )  # fmt: skip
    _emit(
        summary, as_json, lambda s: _console.print(f"wrote {s['episodes']} episodes to {s['path']}")
    )


@demos_app.command("effort")
def demos_effort(
    data: DataDir = Path("data"),
    operator: Annotated[str | None, typer.Option(help="Only this operator's row.")] = None,
    as_json: AsJson = False,
) -> None:
    """Human effort per operator and success gained per human hour per policy version."""
    from demos_store.effort_versions import effort_report, knows_versions, versions_for
    from demos_store.effort_view import render

    with _open(data, as_json, read_only=True) as store:
        report = effort_report(store, versions_for(data))
    if operator is not None:
        rows = [o for o in report.operators if o.operator == operator]
        if not rows:
            fail(
                f"no operator {operator!r} has recorded a demo or claimed a fault", as_json=as_json
            )
        report = dataclasses.replace(report, operators=rows)
    _emit(
        report.as_dict(),
        as_json,
        lambda _: render(report, _console, versions_known=knows_versions()),
    )


@demos_app.command("check")
def demos_check(data: DataDir = Path("data"), as_json: AsJson = False) -> None:
    """Re-check every blob's checksum; exit 1 if anything is missing or corrupt."""
    with _open(data, as_json, read_only=None) as store:
        report = store.verify()
        value: dict[str, object] = {
            "recovery_on_open": store.recovery.as_dict(),
            "verify": report.as_dict(),
        }
        value["read_only"] = store.read_only
    _emit(value, as_json, lambda v: _console.print(v))
    if report.missing or report.corrupt:
        raise typer.Exit(RUNTIME)


_FAULT_COLUMNS = ["id", "status", "demos_accepted", "required_demos", "claimed_by", "created_at"]


@faults_app.command("list")
def faults_list(
    data: DataDir = Path("data"),
    status: Annotated[str | None, typer.Option(help="open, claimed, resolved, discarded.")] = None,
    newest_first: Annotated[
        bool, typer.Option(help="Newest first (default: queue order).")
    ] = False,
    limit: Annotated[int | None, typer.Option(help="At most this many.")] = None,
    as_json: AsJson = False,
) -> None:
    """List faults, oldest first (the order operators work through them)."""
    with _open(data, as_json) as store:
        rows = [
            f.as_dict() for f in store.faults.list(status, newest_first=newest_first, limit=limit)
        ]
    _emit(rows, as_json, lambda v: _table(v, _FAULT_COLUMNS, f"{len(v)} faults"))


@faults_app.command("show")
def faults_show(fault_id: str, data: DataDir = Path("data"), as_json: AsJson = False) -> None:
    """Show a fault, its demos and the operator effort spent on it."""
    with _open(data, as_json) as store:
        value = {
            "fault": store.faults.get(fault_id).as_dict(),
            "demos": [r.id for r in store.list(fault_id=fault_id)],
            "effort": store.faults.effort(fault_id),
        }
    _emit(value, as_json, lambda v: _console.print(v))


@faults_app.command("discard")
def faults_discard(
    fault_id: str,
    reason: Annotated[str, typer.Option(help="Why this fault needs no demos.")],
    data: DataDir = Path("data"),
    as_json: AsJson = False,
) -> None:
    """Discard a fault that is not worth demonstrations (the reason is kept)."""
    with _open(data, as_json) as store:
        fault = store.faults.discard(fault_id, reason).as_dict()
    _emit(fault, as_json, lambda f: _console.print(f"{f['id']}: discarded ({f['discard_reason']})"))
