"""A busy machine on demand: CPU-bound neighbours for tests that must pass under load."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator

LOAD_PROCESSES = 2  # issue 17: the suite passes with two `while True: pass` beside it


@contextlib.contextmanager
def cpu_hogs(n: int = LOAD_PROCESSES) -> Iterator[list[subprocess.Popen]]:
    """``n`` processes spinning ``while True: pass`` (one core each) while the block runs."""
    procs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], env={**os.environ})
        for _ in range(n)
    ]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()
