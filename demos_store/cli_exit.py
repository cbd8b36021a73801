"""How every `avstudio` command fails: one line, on stderr, with the house exit code.

The convention (docs/architecture.md): exit 2 when the command line or an input the user
named (a file, a config, an id, a data directory) cannot be used, exit 1 when the input was
fine and the work failed (a bus that does not answer, a disk that refuses, damage found).
A bug is neither: it raises and shows its traceback.

This module lives in `demos_store` because it is the lowest package every CLI may load
without MuJoCo (stdlib and typer only); `twin`'s CLI modules are the one sanctioned import of
it from the twin (tests/test_architecture.py).
"""

from __future__ import annotations

import json
from typing import NoReturn

import typer

USAGE = 2  # bad usage or input
RUNTIME = 1  # good input, failed work


def fail(message: object, code: int = USAGE, *, as_json: bool = False) -> NoReturn:
    """Print ``error: <message>`` on stderr (``{"error": ...}`` on stdout with ``--json``), exit.

    Plain text, not rich markup: a message holding ``[...]`` (a list, a shape) prints as is.
    """
    text = str(message).strip()
    if as_json:
        typer.echo(json.dumps({"error": text}))
    else:
        typer.echo(f"error: {text}", err=True)
    raise typer.Exit(code)
