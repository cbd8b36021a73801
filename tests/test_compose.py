"""docker-compose.yml and the Dockerfile: valid, and every command line is a real CLI call.

`docker compose config` (or `docker-compose config`) validates the file where one is
installed; the checks below run everywhere: services, images, client-mode Zenoh pointing at the
router, volumes behind each data folder, and each service's command parsed by the `avstudio`
CLI itself (options that the command does not have fail here, not in a container).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from typer.main import get_command

from demos_store import credentials
from tests.polling import scaled

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "docker-compose.yml"
_VAR = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def _expand(value: str) -> str:
    """Compose's `${NAME:-default}` with the defaults (nothing set in the environment)."""
    return _VAR.sub(lambda m: m.group(2) or "", value)


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def _compose_cli() -> list[str] | None:
    docker = shutil.which("docker")
    if (
        docker
        and subprocess.run([docker, "compose", "version"], capture_output=True).returncode == 0
    ):
        return [docker, "compose"]
    legacy = shutil.which("docker-compose")
    return [legacy] if legacy else None


def test_docker_compose_config_validates():
    cli = _compose_cli()
    if cli is None:
        pytest.skip("neither `docker compose` nor `docker-compose` is installed")
    result = subprocess.run(
        [*cli, "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True, cwd=REPO
    )
    assert result.returncode == 0, result.stderr


def test_router_server_and_trainer_with_client_mode_zenoh(compose):
    services = compose["services"]
    assert set(services) == {"credentials", "zenoh", "server", "trainer"}
    assert services["zenoh"]["image"] == "eclipse/zenoh:1.10.2"
    assert any(_expand(p).endswith(":7447") for p in services["zenoh"]["ports"])
    for name in ("server", "trainer"):
        service = services[name]
        assert service["build"] == "." and (REPO / "Dockerfile").is_file()
        assert "zenoh" in service["depends_on"]
        env = {k: _expand(str(v)) for k, v in service["environment"].items()}
        assert env["AVSTUDIO_ZENOH_MODE"] == "client" and env["AVSTUDIO_ZENOH_LISTEN"] == ""
        assert env["AVSTUDIO_ZENOH_CONNECT"] == "tcp/zenoh:7447"  # the router's service name
        command = service["command"]
        data_dir = command[command.index("--data-dir") + 1]
        mounts = [_expand(v).split(":")[1] for v in service["volumes"]]
        assert data_dir in mounts  # the data survives the container
    for volume in ("studio-data", "trainer-data"):
        assert volume in compose["volumes"]
    for port in services["server"]["ports"]:
        assert _expand(port).startswith("127.0.0.1:")  # loopback unless told otherwise


def test_the_router_admits_only_the_credentials_users(compose, tmp_path):
    """The one-shot service makes the set the router, the studio and the trainer all mount."""
    services = compose["services"]
    make = services["credentials"]["command"]
    assert make[:2] == ["bus", "credentials"]
    out = make[make.index("--out") + 1]
    assert services["zenoh"]["depends_on"]["credentials"]["condition"] == (
        "service_completed_successfully"
    )
    assert services["zenoh"]["command"] == ["-c", f"{out}/router.json5"]
    mounts = {
        name: {v.split(":")[1] for v in s["volumes"] if v.startswith("bus-credentials:")}
        for name, s in services.items()
    }
    assert mounts["credentials"] == mounts["zenoh"] == {out}
    assert mounts["server"] == {"/data/studio/credentials"}  # the studio's <data>/credentials
    assert services["trainer"]["environment"]["AVSTUDIO_CREDENTIALS"] == f"{out}/trainer.json"
    assert mounts["trainer"] == {out}
    credentials.make(tmp_path / "c")
    router = credentials.write_router_config(tmp_path / "c", router_dir=out)
    assert f'"dictionary_file": "{out}/zenoh-users.txt"' in router.read_text()


@pytest.mark.parametrize("service", ["server", "trainer", "credentials"])
def test_each_command_line_parses_with_the_real_cli(compose, service):
    from server.cli import app

    command = [_expand(str(a)) for a in compose["services"][service]["command"]]
    root = get_command(app)
    sub = root.commands[command[0]]  # an unknown sub-command fails here
    if service == "credentials":  # a group: `bus credentials`
        sub = sub.commands[command[1]]
        with sub.make_context(command[1], command[2:], resilient_parsing=False) as ctx:
            assert ctx.params["out"] == Path("/credentials")
        return
    with sub.make_context(command[0], command[1:], resilient_parsing=False) as ctx:
        params = ctx.params  # unknown options or bad values raise click.UsageError
    assert params["data_dir"] == Path(command[command.index("--data-dir") + 1])
    if service == "server":
        assert params["host"] == "0.0.0.0" and params["api_port"] == 8000
    else:
        assert params["configs"] == Path("/app/configs")
    help_text = subprocess.run(
        [str(REPO / ".venv" / "bin" / "avstudio"), command[0], "--help"],
        capture_output=True, text=True, cwd=REPO, timeout=scaled(120),
    ).stdout  # fmt: skip
    for option in (a for a in command if a.startswith("--")):
        assert option in help_text


def test_the_dockerfile_builds_one_image_for_both(compose):
    text = (REPO / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim$", text, re.M)
    assert "libusb-1.0-0" in text  # open3d
    for folder in ("twin", "demos_store", "trainer", "server", "configs", "webui"):
        assert f"COPY {folder} ./{folder}" in text and (REPO / folder).is_dir()
    assert 'ENTRYPOINT ["avstudio"]' in text
    ignored = (REPO / ".dockerignore").read_text().split()
    assert {".git", ".venv", "data"} <= set(ignored)
