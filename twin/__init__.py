"""The MuJoCo digital twin of a bin-picking cell.

``import twin`` registers ``gymnasium.make("avstudio/BinPicking-v1")`` (the default, the
version the existing reports and policies were made in), ``"avstudio/BinPicking-v2"`` (a
held grasp, collision along the motion, potential-based shaping; :mod:`twin.env_v2`) and
``"avstudio/BinPicking-v3"`` (v2 whose planner hands over a grasp that holds; :mod:`twin.env_v3`).
What a version id fixes, and when a change needs a new one: :mod:`twin.versions`.
"""

import importlib
from typing import Any

import gymnasium

# Loaded on first use (PEP 562): `import twin` is also what every `twin.*` import runs, and the
# env modules pull in MuJoCo and trimesh (≈ 3 s on a busy machine); `avstudio perceive
# --studio`, `--help` and the perception core need none of them.
_LAZY = {
    "BinPickingEnv": "twin.env",
    "BinPickingEnvV2": "twin.env_v2",
    "BinPickingEnvV3": "twin.env_v3",
    "EnvConfig": "twin.env_config",
    "EnvConfigError": "twin.env_config",
    "SceneConfig": "twin.scene",
}

ENV_ID = "avstudio/BinPicking-v1"
ENV_ID_V2 = "avstudio/BinPicking-v2"
ENV_ID_V3 = "avstudio/BinPicking-v3"
# The fingerprint of each registered version's reward, observation and action defaults
# (twin.versions): a changed default fails tests/twin/test_versions.py until it is a new id.
ENV_FINGERPRINTS = {
    ENV_ID: "9d5895f477a90870",
    ENV_ID_V2: "272a227d9316cf75",
    ENV_ID_V3: "020620ddb4ce5705",
}

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="twin.env:BinPickingEnv")
if ENV_ID_V2 not in gymnasium.registry:
    gymnasium.register(id=ENV_ID_V2, entry_point="twin.env_v2:BinPickingEnvV2")
if ENV_ID_V3 not in gymnasium.registry:
    gymnasium.register(id=ENV_ID_V3, entry_point="twin.env_v3:BinPickingEnvV3")

__all__ = [
    "ENV_FINGERPRINTS",
    "ENV_ID",
    "ENV_ID_V2",
    "ENV_ID_V3",
    "BinPickingEnv",
    "BinPickingEnvV2",
    "BinPickingEnvV3",
    "EnvConfig",
    "EnvConfigError",
    "SceneConfig",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'twin' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
