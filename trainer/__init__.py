"""Weighted RL-IL on stable-baselines3: HybridPPO/HybridSAC with BC and GAIL, configs, training.

Modules, one concept each: `bc` (behavioral cloning), `gail` (discriminator reward), `hybrid`
(what both algorithms share), `ppo` / `sac` (the algorithms), `demos` (demonstration arrays and
their weights), `config` (method YAML files), `callbacks` (dense schedule, checkpoints,
metrics), `train` (one training run), `cli` (the `avstudio train` command).
"""
