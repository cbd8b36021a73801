"""Weighted RL-IL on stable-baselines3: HybridPPO/HybridSAC with BC and GAIL, configs, training,
experiments, policy versions and the trainer service.

Modules, one concept each (docs/trainer.md; the layering: docs/architecture.md):

- Algorithms: `hybrid` (what both share), `ppo` / `sac` (HybridPPO, HybridSAC), `bc`
  (behavioral cloning), `gail` (discriminator reward), `qfilter` (Q-filtered / advantage-weighted
  BC), `anchor` (the demo anchor, a floor under log σ), `guide` (a frozen BC policy), `jsrl`
  (guide roll-ins), `rlpd` / `rlpd_buffer` / `ensemble_critic` (SAC in the RLPD recipe).
- Data and configs: `demos` (demonstration arrays and their weights), `demo_requirements`
  (how many demos a method's selection needs and has: the trainer's refusal and the start
  page's check), `recording` (twin rollouts as store episodes), `config` (method YAML
  files), `algorithm_config`,
  `guidance_config` and `rlpd_config` (their sections), `errors` (`TrainerError`, the
  package's one error root).
- A run: `train` (one training run), `callbacks` (dense schedule, checkpoints, metrics),
  `validation` (the deployed, validated checkpoint), `checkpoint_data` (a checkpoint as data),
  `cli` (`avstudio train`, `avstudio experiment`).
- Experiments and reports: `experiment` (RL vs RL-IL vs REF end to end), `experiment_options`
  and `experiment_phases` (its flags; its faults, scores and references), `collect` (its demos
  and faults), `runs` (the local process pool), `backends`, `ray_backend`, `ray_worker`,
  `ray_collect`, `ray_tasks`, `run_storage` (the Ray backend), `evaluate`, `scoring`, `stats`,
  `report`, `report_deployed`.
- Policy versions: `policies` (the registry), `policy_model` (weights as safetensors),
  `policy_bundle` (the signed wire form), `policy_info`, `policy_errors`, `policy_convert`
  (`avstudio policies convert`), `signing` (Ed25519).
- The trainer service: `service` (demos in, jobs, progress and policies out), `service_bus`
  (its Zenoh keys' handlers and puts), `service_cli` (`avstudio trainer-service`),
  `service_worker` / `worker_process` (a job's process), `ray_service` (jobs as Ray tasks),
  `jobs` (`JobSpec`, `JobQueue`), `methods` (the method configs a job may name, with their
  descriptions), `service_wire` (key space and messages), `service_client` (the studio's
  side).
"""
