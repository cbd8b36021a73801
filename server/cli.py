"""The `avstudio` command: one root that gathers each package's sub-commands.

Each sub-command's module is imported when that sub-command runs (or is listed), not before:
`avstudio serve` loads the studio (MuJoCo, the env, the trainer's policies), which
`avstudio perceive --studio`, `avstudio demos list` or `--help` of one command do not need
(`avstudio perceive --help` started in ≈ 4 s with every module loaded, issue 18).
"""

from __future__ import annotations

import importlib
from typing import Any

import typer
import typer.main
from typer.core import TyperGroup

# name → (module, attribute): a typer.Typer (a group) or a command function, in help order
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "twin": ("twin.cli", "app"),
    "demos": ("server.demos_cli", "demos_app"),  # + the studio's policy versions (effort)
    "faults": ("demos_store.cli", "faults_app"),
    "train": ("trainer.cli", "train_command"),
    "experiment": ("trainer.cli", "experiment_command"),
    "perceive": ("twin.perception.cli", "perceive_app"),
    "serve": ("server.serve", "serve_command"),
    "trainer-service": ("trainer.service_cli", "trainer_service_command"),
    "bus": ("server.bus_cli", "bus_app"),
    "policies": ("trainer.policy_convert", "policies_app"),
}


def load_command(name: str) -> Any:
    """The click command of one sub-command, its module imported now."""
    module, attr = SUBCOMMANDS[name]
    target: Any = getattr(importlib.import_module(module), attr)
    # registered on a throwaway group exactly as on the root (add_typer / command), so each
    # comes out as before: a one-command Typer stays a group (`avstudio policies convert`)
    holder = typer.Typer()
    holder.callback()(_holder)
    if isinstance(target, typer.Typer):
        holder.add_typer(target, name=name)
    else:
        holder.command(name)(target)
    group: Any = typer.main.get_command(holder)
    return group.commands[name]


def _holder() -> None:
    """The throwaway group's callback (a group needs one to be a group)."""


class _Commands(dict):
    """``group.commands``: a sub-command is loaded the first time it is looked up by name."""

    def __missing__(self, name: str) -> Any:
        if name not in SUBCOMMANDS:
            raise KeyError(name)
        command = self[name] = load_command(name)
        return command


class LazyGroup(TyperGroup):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.commands = _Commands(self.commands)

    def list_commands(self, ctx: Any) -> list[str]:
        return list(SUBCOMMANDS)

    def get_command(self, ctx: Any, cmd_name: str) -> Any | None:
        return self.commands[cmd_name] if cmd_name in SUBCOMMANDS else None


app = typer.Typer(
    cls=LazyGroup,
    help="AV Studio: bin-picking twin, demonstrations, training and the operator studio.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """A callback makes the root a group even with no command registered on it here."""


if __name__ == "__main__":
    app()
