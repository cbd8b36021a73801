# Variant of configs/rl_il_qfilter.yaml: PPO starts at the BC clone (issue 14; not shipped).
method: rl_il_qfilter_warm
description: rl_il_qfilter whose actor starts as the clone of the demos (behavioral_cloning.pretrain_steps 3000)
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
  log_std_min: -1.6       # σ floor 0.2: PPO may not shrink the noise below it
reward_signals:
  extrinsic:
    strength: 1.0
    gamma: 0.99
  gail:
    strength: 0.01        # paper: 0.1; at 0.1 the always-positive GAIL reward (up to 200
                          # steps × 0.07) outweighs the +1 of a grasp: measured, the policy stops
                          # grasping after ~250k steps and farms it until timeout (survival bias)
    gamma: 0.99
    use_actions: false    # ML-Agents default: discriminate observations only
    use_vail: false
    learning_rate: 3.0e-4
    hidden_units: 128
    num_layers: 2
    gradient_penalty: 10.0
    num_epoch: 3          # passes over the rollout (ML-Agents: PPO's 10 epochs = 80 steps per
                          # rollout, 42 % overhead; 3 passes = 24 steps, see docs/benchmarks.md)
    batch_size: 256       # samples per discriminator step: one step per PPO minibatch (as
                          # ML-Agents) on half of it, for half the cost (docs/benchmarks.md)
    absorbing: true       # DAC: terminal steps (not time-outs) lead to an absorbing state
    time_feature: false   # D never sees t / max_steps (obs 31): no reward for the demos' pace
behavioral_cloning:
  strength: 1.0             # the full PPO rate: the Q-filter, not a schedule, bounds the pull
  steps_fraction: 0         # constant rate: never switched off, the Q-filter fades it instead
  loss: mse
  num_epoch: 3
  batch_size: 512
  samples_per_update: 4096  # one rollout's worth of demo steps per epoch
  pretrain_steps: 3000      # issue-14 variant: start at the clone (bench/bc_ceiling.py's fit size)
  q_filter:                 # a demo step pulls only where its return beats V(s) (Nair et al. 2018)
    mode: q
dense_reward:
  enabled: true
  until_fraction: 0.6666667
sample_weights:
  enabled: false
demos:
  - {mode: vr, status: accepted, fault: false, limit: 350}
checkpoint_interval: 100000
keep_checkpoints: 5
validation:               # validated deployment (trainer/validation.py): the measurement, alike
  checkpoint_every: 50000 # for every method: checkpoints scored on the validation seed range
  episodes: 100           # (4e6+), the best deployed; 0 here = deploy the final policy
