# `sonarfollow run`: the whole job. Paths are relative to the repository.
train_config: configs/train/ppo.yaml
env_config: null          # partial YAML over configs/env/default.yaml
seeds: 20                 # held-out seeds per scenario for every evaluation stage (180 episodes)
train_seeds: [0]          # training seeds: each trained, the best on validation goes on (e.g. [0, 1, 2])
from_shipped: false       # true: skip training, start from the shipped policy
workers: null             # processes for the evaluations (null: one per core)
qat: null                 # quantisation-aware fine-tuning for the export and int8 evaluations (null: the default)
quick:                    # what --quick changes: tiny budgets, a first look in < 3 minutes
  seeds: 1
  episode_duration_s: 6.0
  train:
    total_timesteps: 4096
    n_envs: 2
    ppo: {n_steps: 512, batch_size: 256, n_epochs: 2}
    behaviour_cloning: {episodes: 7, epochs: 5, dagger_iterations: 1, critic_warmup_steps: 0}
    eval: {interval_steps: 100000, seeds: 1, final_seeds: 1, finalists: 1}
    checkpoint_interval_steps: 100000
