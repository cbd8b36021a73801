# Default RL: PPO alone, the paper's schedule, validated deployment (best of the 50k-step checkpoints).
# RL: PPO alone, the paper's baseline (Blank et al., FAIM 2022). Dense shaping for the first two
# thirds of the run (paper: 2e7 / 3e7), as a fraction so `avstudio train --steps N` scales it.
# Hyperparameters are identical in rl.yaml, rl_il.yaml and ref.yaml.
method: rl
description: PPO on the extrinsic reward, no demonstrations
trainer_type: ppo
max_steps: 1000000
seed: 0
env:
  id: avstudio/BinPicking-v1
  n_envs: 8
hyperparameters:
  learning_rate: 3.0e-4
  learning_rate_schedule: constant
  n_steps: 256            # per env: a rollout is n_steps × n_envs = 2048 steps
  batch_size: 256
  n_epochs: 10
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
network_settings:
  hidden_units: 128
  num_layers: 2
  activation: tanh
  log_std_init: -1.0      # exploration noise SD 0.37 of the action range
reward_signals:
  extrinsic:
    strength: 1.0
    gamma: 0.99
dense_reward:
  enabled: true
  until_fraction: 0.6666667
sample_weights:
  enabled: false
demos: []
checkpoint_interval: 100000
keep_checkpoints: 5
validation:               # validated deployment (trainer/validation.py): the measurement, alike
  checkpoint_every: 50000 # for every method: checkpoints scored on the validation seed range
  episodes: 100           # (4e6+), the best deployed; 0 here = deploy the final policy
