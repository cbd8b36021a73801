"""The `avstudio` root loads a sub-command's module only when that sub-command runs: every
command is still there, and `perceive --help` / `perceive --studio` pay no studio, MuJoCo,
open3d or torch import (issue 18's cold start)."""

from __future__ import annotations

import json
import subprocess
import sys

import typer.main

from server.cli import SUBCOMMANDS, app
from tests.closed_loop_support import REPO, _env

HEAVY = ("mujoco", "open3d", "torch", "trimesh", "scipy", "server.serve", "server.core.studio")


def test_every_sub_command_is_listed_and_loads():
    root = typer.main.get_command(app)
    assert root.list_commands(None) == list(SUBCOMMANDS)
    assert set(root.commands["policies"].commands) == {"convert"}  # a one-command group stays
    assert {"--depth", "--studio", "--token"} <= {
        p.opts[0] for p in root.commands["perceive"].params
    }
    assert "--warm-perception" in {p.opts[0] for p in root.commands["serve"].params}
    assert root.get_command(None, "nothing") is None


def test_perceive_help_imports_none_of_the_heavy_modules():
    code = (
        "import json, sys\n"
        "from typer.testing import CliRunner\n"
        "from server.cli import app\n"
        "r = CliRunner().invoke(app, ['perceive', '--help'])\n"
        "assert r.exit_code == 0 and '--studio' in r.output, r.output\n"
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=_env(), capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []
