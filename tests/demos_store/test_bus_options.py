"""Both commands that open a bus take the same --zenoh-* flags, declared once."""

from __future__ import annotations

import typer.main

from server.cli import app


def _zenoh_options(name: str) -> dict[str, str]:
    command = typer.main.get_command(app).commands[name]
    return {p.opts[0]: p.help for p in command.params if p.opts[0].startswith("--zenoh-")}


def test_serve_and_the_trainer_service_share_their_bus_flags():
    serve, service = _zenoh_options("serve"), _zenoh_options("trainer-service")
    assert set(serve) == set(service) == {
        "--zenoh-listen", "--zenoh-connect", "--zenoh-mode", "--zenoh-wait",
    }  # fmt: skip
    assert serve["--zenoh-connect"] == service["--zenoh-connect"]
    assert serve["--zenoh-wait"] == service["--zenoh-wait"]
    for flag in ("--zenoh-listen", "--zenoh-mode"):  # the same rule, each command's default
        assert "AVSTUDIO_ZENOH_" in serve[flag] and "AVSTUDIO_ZENOH_" in service[flag]
    assert "router" in service["--zenoh-mode"] and "'off'" in serve["--zenoh-listen"]
