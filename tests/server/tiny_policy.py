"""A barely trained twin policy for the server tests (fails a lot, which is what they need)."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from tests.trainer.support import small_config
from trainer.train import train

STEPS = 512


@functools.cache
def tiny_run() -> Path:
    """A finished `trainer.train.train` run dir: 512 PPO steps on the twin (≈ 4 s, once)."""
    out = Path(tempfile.mkdtemp(prefix="avstudio-tiny-policy-"))
    atexit.register(shutil.rmtree, out, True)
    config = small_config("rl", steps=STEPS, **{"env.kwargs": {"pool_size": 2}})
    train(config, out_dir=out / "run", progress_bar=False, torch_threads=1)
    return out / "run"


def add_policy(studio, version: str | None = None, activate: bool = True) -> str:
    """Register the tiny run in a studio's registry (under `version`) and activate it."""
    info = studio.policies.add_run(tiny_run(), version=version)
    if activate:
        studio.policies.activate(info.version)
    return info.version
