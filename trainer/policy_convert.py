"""`avstudio policies convert`: rewrite old `policy.zip` versions as safetensors, once.

Registries written before the safetensors format hold an SB3 `policy.zip` per version, which
`PolicyRegistry.load` refuses (it is pickled code). This command, run by the owner of the data
folder on their own files, loads each such zip one last time, writes `policy.safetensors` +
`policy.json` in its place (same version name, the old hash kept in `meta.converted_from`) and
deletes the zip. Versions already converted are left alone, so running it twice is harmless.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated

import typer

from demos_store.cli_exit import RUNTIME, fail
from trainer.policies import LEGACY, SPEC, WEIGHTS, PolicyError, PolicyInfo, PolicyRegistry

policies_app = typer.Typer(
    help="Policy versions in a data folder (studio or trainer service).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def convert_version(registry: PolicyRegistry, version: str) -> PolicyInfo:
    """Rewrite one old version as safetensors (no-op for one that is converted already).

    This unpickles the version's SB3 zip: only for a registry of your own.
    """
    from trainer.policy_model import from_sb3_zip

    if not registry.is_legacy(version):
        return registry.get(version)
    folder = registry.path(version)
    meta = json.loads((folder / "meta.json").read_text())
    old_sha = hashlib.sha256((folder / LEGACY).read_bytes()).hexdigest()
    if old_sha != meta.get("sha256"):
        raise PolicyError(f"policy {version}: {LEGACY} does not match its sha256: not converted")
    weights, spec = from_sb3_zip(folder / LEGACY)
    meta |= {"sha256": hashlib.sha256(weights).hexdigest(), "converted_from": {LEGACY: old_sha}}
    files = {WEIGHTS: weights, SPEC: json.dumps(spec).encode()}
    files |= {n: (folder / n).read_bytes() for n in ("config.yaml", "metrics.json")}
    files["meta.json"] = json.dumps(meta, indent=1).encode()
    return registry.rewrite(version, files)


def convert_registry(registry: PolicyRegistry) -> tuple[list[str], dict[str, str]]:
    """Convert every old version: (converted versions, {version: why it failed})."""
    done: list[str] = []
    failed: dict[str, str] = {}
    for version in registry.legacy_versions():
        try:
            convert_version(registry, version)
            done.append(version)
        except (PolicyError, OSError, ValueError) as exc:
            failed[version] = str(exc)
    return done, failed


@policies_app.command("convert")
def convert_command(
    data_dir: Annotated[
        Path,
        typer.Option(
            envvar="AVSTUDIO_DATA",
            help="The studio's (or trainer service's) data folder; converts <data-dir>/policies.",
        ),
    ] = Path("data"),
) -> None:
    """Rewrite every old policy.zip version under DATA_DIR/policies as safetensors, once."""
    root = data_dir / "policies"
    if not root.is_dir():
        fail(f"{root} does not exist (is --data-dir the studio's data folder?)")
    done, failed = convert_registry(PolicyRegistry(root))
    for version in done:
        typer.echo(f"converted {version}")
    for version, why in failed.items():
        typer.echo(f"error: {version}: {why}", err=True)
    if not done and not failed:
        typer.echo(f"nothing to convert in {root}")
    raise typer.Exit(RUNTIME if failed else 0)
