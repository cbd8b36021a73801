"""Fuzz the studio's REST API from its own OpenAPI with schemathesis (``make fuzz``).

Starts a real ``avstudio serve`` on free loopback ports (its own data directory and token),
then runs ``schemathesis run`` against ``/api/openapi.json`` with every check and every phase,
once with the bearer token and once without; ``--examples`` caps the generated cases per
operation. What counts as a failure and what is expected is in tests/security/fuzz_support.py.
Exit status 1 when either run found a server error or a spec violation.

    python bench/fuzz_api.py [--examples 50] [--seed S] [--workers 1] [--json]
    python bench/fuzz_api.py --url http://127.0.0.1:8000 --token T   # a studio already up
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.e2e.studio import start_studio, stop_studio
from tests.security.fuzz_support import clean, fuzz


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=50, help="cases per operation")
    parser.add_argument("--seed", type=int, default=None, help="default: a random one")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--url", help="fuzz this studio instead of starting one")
    parser.add_argument("--token", help="its token (with --url)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if bool(args.url) != bool(args.token):
        parser.error("--url and --token go together")
    seed = args.seed if args.seed is not None else random.randrange(2**31)
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="avstudio-fuzz-studio-") as tmp:
        studio = None if args.url else start_studio(Path(tmp), token="fuzz-token")
        try:
            url = args.url or studio.base_url
            token = args.token or studio.token
            runs = fuzz(url, token, args.examples, seed, args.workers)
            alive = studio is None or studio.process.poll() is None
        finally:
            if studio is not None:
                stop_studio(studio)
    result = {
        "examples_per_operation": args.examples,
        "seed": seed,
        "studio_alive_after": alive,
        "wall_s": round(time.monotonic() - started, 1),
        "runs": [{k: v for k, v in run.items() if k != "output"} for run in runs],
    }
    ok = alive and all(clean(run) for run in runs)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for run in runs:
            if not clean(run):
                print(run["output"])
        for run in result["runs"]:
            found = sum(run["violations"].values())
            print(
                f"auth={run['auth']:5} operations={run['operations']} examples={run['examples']} "
                f"server_errors={run['server_errors']} violations={found} "
                f"{run['violations'] or ''} wall={run['wall_s']} s"
            )
        print(f"seed {seed}; studio alive after: {alive}; total {result['wall_s']} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
