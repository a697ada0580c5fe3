# PPO on SonarFollow-v0 (stable-baselines3). `sonarfollow train --config configs/train/ppo.yaml`
schema_version: 2            # of this file's layout; run folders of older versions are migrated on --resume
seed: 0                      # 0..399; every seed of the run derives from it
total_timesteps: 3000000       # 3.0 M (2.0 M: configs/train/ppo_2m.yaml; chosen on validation seeds, README Results)
n_envs: 8                    # parallel envs (subprocesses spread over the cores)
env_config: configs/env/randomized.yaml  # partial YAML over configs/env/default.yaml (null: the nominal world); randomised by default
env_overrides:               # over env_config, for training only
  randomization: {nominal_prob: 0.25}  # a quarter of the episodes in the nominal world (the mix)
nominal_ramp_steps: 1500000  # the randomisation phased in: nominal share 1 -> 0.25 over the first 1.5 M steps (0: the mix from the start)
policy:
  actor: [16, 16]            # exported to the Uno (<= 2 x 32, ReLU); 16x16 meets 16k cycles/inference
  critic: [64, 64]           # stays on the host
  log_std_init: -1.5
  asymmetric: true           # the critic also sees privileged state (true gap, bearing, leader velocity, echoes)
ppo:
  learning_rate: 0.00003
  learning_rate_final: null   # anneal linearly to this by total_timesteps (null: constant; 3e-6 slowed seed 0: best 0.03 vs 0.15)
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null            # early stop of an update's epochs past this approximate KL (null: off)
behaviour_cloning:           # warm start the actor from the S-path controller
  enabled: true
  episodes: 28               # S-path rollouts per round (all scenarios, training seeds)
  epochs: 40
  learning_rate: 0.002
  dagger_iterations: 5       # student drives, S-path labels, refit (against compounding errors)
  critic_warmup_steps: 100000 # PPO steps with the cloned actor frozen while the critic learns
eval:
  interval_steps: 100000     # fast subset of the suite every this many steps; best model kept
  seeds: 6                   # per scenario, on validation seeds (apart from training and the suite): 54 episodes
  final_seeds: 20            # the full suite at the end (180 episodes)
  finalists: 4               # the 4 best by that score run again at the end on 20 fresh validation seeds
  finalist_seeds: 20         # per scenario, nominal and randomised (360 episodes each): the best is kept
checkpoint_interval_steps: 100000
