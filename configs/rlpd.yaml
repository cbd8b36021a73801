# RLPD: SAC with half of every batch from the demos (Sirius-weighted), 10 LayerNorm critics (2-of-10 target), UTD 2, validated deployment.
# RLPD (Ball et al. 2023, the learner inside HIL-SERL) on the REF demo set: 100 accepted VR demos
# plus 250 accepted AV fault-clearance demos sit in the replay buffer's demo half for the whole
# run; label weights (sample_weights) are the demo rows' sampling probabilities. No BC, no GAIL.
# Update-to-data is gradient_steps (one env, train_freq 1); the actor and the temperature take
# one step per env step after the critics' (rlpd.actor_every_step: false). Sparse reward only
# (dense shaping off): the demos' stored rewards are the sparse outcome (the experiment records
# with shaping off), and online rows must be on the same scale as the demo rows they sit beside.
# See docs/trainer.md "RLPD" for the evidence.
method: rlpd
description: SAC in the RLPD recipe (symmetric demo sampling, LayerNorm critic ensemble, UTD 2) on VR + AV fault-clearance demos
trainer_type: sac
max_steps: 1000000
seed: 0
env:
  id: avstudio/BinPicking-v1
  n_envs: 1
hyperparameters:
  learning_rate: 3.0e-4
  learning_rate_schedule: constant
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256         # 128 demo rows + 128 online rows
  tau: 0.005
  train_freq: 1
  gradient_steps: 2       # update-to-data 2 (RLPD: up to 20; costs CPU linearly)
  ent_coef: auto
network_settings:
  hidden_units: 128
  num_layers: 2
  activation: relu
  log_std_init: 0.0
reward_signals:
  extrinsic:
    strength: 1.0
    gamma: 0.99
dense_reward:
  enabled: false          # sparse, like the stored demo rewards
sample_weights:
  enabled: true           # Sirius: interventions 2.0, pre-intervention robot steps 0.1
demos:
  - {mode: vr, status: accepted, fault: false, limit: 100}
  - {mode: av, status: accepted, fault: true, limit: 250}
rlpd:
  demo_fraction: 0.5      # symmetric sampling
  n_critics: 10
  target_subset: 2        # TD target: min over a random 2 of the 10 target critics
  layer_norm: true
  actor_q: mean           # the actor maximises the ensemble mean
  actor_every_step: false
checkpoint_interval: 100000
keep_checkpoints: 5
validation:
  checkpoint_every: 50000
  episodes: 100
