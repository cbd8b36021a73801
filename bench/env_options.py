"""`--env-kwargs` for the bench scripts: env options as a JSON object, refused with a CLI error."""

from __future__ import annotations

import argparse
import json
from typing import Any


def env_kwargs(parser: argparse.ArgumentParser, text: str) -> dict[str, Any]:
    """The JSON object `text`, or the parser's error line (exit 2) saying what is wrong."""
    try:
        kwargs = json.loads(text)
    except json.JSONDecodeError as exc:
        parser.error(f"--env-kwargs is not JSON: {exc}")
    if not isinstance(kwargs, dict):
        parser.error("--env-kwargs must be a JSON object of env options")
    return kwargs
