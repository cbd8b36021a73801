method: rl_il_qfilter
description: PPO + Q-filtered BC (constant, no schedule end) + GAIL on 350 VR demos,
  log sigma floored
trainer_type: ppo
max_steps: 200000
seed: 0
env:
  id: avstudio/BinPicking-v3
  n_envs: 8
  vec_env: dummy
  kwargs: {}
hyperparameters:
  learning_rate: 0.0003
  learning_rate_schedule: constant
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  normalize_advantage: true
network_settings:
  hidden_units: 128
  num_layers: 2
  activation: tanh
  log_std_init: -1.0
  log_std_min: -1.6
reward_signals:
  extrinsic:
    strength: 1.0
    gamma: 0.99
  gail:
    strength: 0.01
    gamma: 0.99
    use_actions: false
    use_vail: false
    learning_rate: 0.0003
    hidden_units: 128
    num_layers: 2
    gradient_penalty: 10.0
    batch_size: 256
    num_epoch: 3
    absorbing: true
    time_feature: false
    ignore_obs: []
behavioral_cloning:
  strength: 1.0
  steps: null
  steps_fraction: 0.0
  loss: mse
  num_epoch: 3
  batch_size: 512
  samples_per_update: 4096
  q_filter:
    mode: q
    beta: 0.1
    max_weight: 20.0
dense_reward:
  enabled: true
  until_step: null
  until_fraction: 0.6666667
sample_weights:
  enabled: false
  by_label:
    '-1': 1.0
    '0': 1.0
    '1': 2.0
    '-10': 0.1
demos:
- mode: vr
  status: accepted
  fault: false
  limit: 350
checkpoint_interval: 100000
keep_checkpoints: 5
validation:
  checkpoint_every: 25000
  episodes: 50
