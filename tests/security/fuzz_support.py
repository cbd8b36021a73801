"""Run ``schemathesis run`` against a studio's OpenAPI and sum up what it found.

`bench/fuzz_api.py` (``make fuzz``) and ``tests/security/test_openapi_fuzz.py`` both call
`fuzz`: all checks, all phases (examples, coverage, fuzzing, stateful), once per auth mode
(``token``: every request carries the bearer token; ``none``: none does). The answer counts
server errors (ST101: any 5xx not documented as expected below) and spec violations (every
other failed check: undocumented status, response not matching its schema, valid data
refused, invalid data accepted, a wrong ``Allow`` header, ...).

Expected answers that are not failures, each for a reason a schema cannot carry:

- ``POST /api/train`` and ``POST /api/train/{job_id}/cancel`` answer their documented 503
  while no trainer service is on the bus; the fuzz studio runs without one, since a real
  one would train on every accepted request.
- ``POST /api/scenes`` and ``POST /api/perceive``: a form that matches the schema can still
  hold a file that is not a readable cloud, depth image or snapshot (or a depth PNG without
  ``depth_scale`` and ``intrinsics``); the documented 422 says so, and valid-data acceptance
  allows it.

Nothing is excluded: the OpenAPI holds no long-poll or WebSocket operation (the XR socket and
the viser proxy are not in it), and what the fuzzer creates or deletes is its own studio's.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
SERVER_ERROR = "ST101"
CONFIG = """\
hooks = "tests.security.fuzz_hooks"

[[operations]]
include-name = ["POST /api/train", "POST /api/train/{job_id}/cancel"]
checks.not_a_server_error.expected-statuses = ["2xx", "3xx", "4xx", "503"]

[[operations]]
include-name = ["POST /api/scenes", "POST /api/perceive"]
checks.positive_data_acceptance.expected-statuses = ["2xx", "401", "403", "409", "422"]
"""


def schemathesis_cli() -> str:
    """The ``schemathesis`` executable beside this interpreter (the project venv)."""
    beside = Path(sys.executable).with_name("schemathesis")
    found = str(beside) if beside.is_file() else shutil.which("schemathesis")
    if not found:
        raise RuntimeError("schemathesis is not installed: pip install -e '.[dev]'")
    return found


def run_once(
    base_url: str,
    token: str | None,
    examples: int,
    seed: int,
    workers: int = 1,
    timeout_s: float = 3600.0,
    extra_config: str = "",
) -> dict[str, Any]:
    """One ``schemathesis run``; its figures from the JSON report, plus the text output.

    ``extra_config``: more ``schemathesis.toml`` text (e.g. per-operation limits)."""
    with tempfile.TemporaryDirectory(prefix="avstudio-fuzz-") as tmp:
        config = Path(tmp) / "schemathesis.toml"
        config.write_text(CONFIG + extra_config)
        report = Path(tmp) / "report.json"
        cmd = [
            schemathesis_cli(),
            "--config-file",
            str(config),
            "run",
            f"{base_url}/api/openapi.json",
            "--checks",
            "all",
            "--max-examples",
            str(examples),
            "--seed",
            str(seed),
            "--workers",
            str(workers),
            "--request-timeout",
            "30",
            "--generation-database",
            "none",
            "--no-color",
            "--report",
            "json",
            "--report-json-path",
            str(report),
        ]
        if token is not None:
            cmd += ["--header", f"Authorization: Bearer {token}"]
        started = time.monotonic()
        env = {**os.environ, "PYTHONPATH": str(REPO)}  # for the hooks module
        done = subprocess.run(
            cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout_s, check=False
        )
        wall_s = time.monotonic() - started
        if not report.is_file():
            raise RuntimeError(f"schemathesis wrote no report:\n{done.stdout}\n{done.stderr}")
        data = json.loads(report.read_text())
    return summarize(data, "token" if token is not None else "none", wall_s, done.stdout)


def summarize(data: dict[str, Any], auth: str, wall_s: float, output: str) -> dict[str, Any]:
    """Figures of one run: operations, examples, server errors, violations per check."""
    server_errors = 0
    violations: dict[str, int] = {}
    for failure in data.get("failures", []):
        if failure["code"] == SERVER_ERROR:
            server_errors += failure["count"]
        else:
            key = f"{failure['code']} {failure['title']}"
            violations[key] = violations.get(key, 0) + failure["count"]
    return {
        "auth": auth,
        "operations": data["operations"]["tested"],
        "examples": data["test_cases"]["generated"],
        "server_errors": server_errors,
        "violations": violations,
        "errors": len(data.get("errors", [])),
        "warnings": {k: v for k, v in data.get("warnings", {}).items() if v},
        "complete": data.get("complete", False),
        "wall_s": round(wall_s, 1),
        "output": output,
    }


def fuzz(
    base_url: str, token: str, examples: int, seed: int, workers: int = 1
) -> list[dict[str, Any]]:
    """Both auth modes, with the token first."""
    return [run_once(base_url, t, examples, seed, workers) for t in (token, None)]


def clean(run: dict[str, Any]) -> bool:
    return (
        run["complete"]
        and run["server_errors"] == 0
        and not run["violations"]
        and not run["errors"]
    )
