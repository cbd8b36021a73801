# RL-IL with a DAPG demo term inside the PPO step (weight 0.1 -> 0 linearly at 2/3 of the run) instead of the separate BC; sigma floor.
method: rl_il_dapg
description: PPO + DAPG demo anchor (decaying) + GAIL on 350 VR demos, log sigma floored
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
demo_anchor:              # demo NLL (mean only, sigma held) in the PPO objective (Rajeswaran et al. 2018)
  kind: dapg
  weight: 0.1
  decay: linear
  steps_fraction: 0.6666667
  batch_size: 256
