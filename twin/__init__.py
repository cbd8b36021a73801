"""The MuJoCo digital twin of a bin-picking cell.

``import twin`` registers ``gymnasium.make("avstudio/BinPicking-v1")``.
"""

import gymnasium

from twin.env import BinPickingEnv
from twin.env_config import EnvConfig, EnvConfigError
from twin.scene import SceneConfig

ENV_ID = "avstudio/BinPicking-v1"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="twin.env:BinPickingEnv")

__all__ = ["ENV_ID", "BinPickingEnv", "EnvConfig", "EnvConfigError", "SceneConfig"]
