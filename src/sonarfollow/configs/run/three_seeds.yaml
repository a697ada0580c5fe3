# `sonarfollow run --config configs/run/three_seeds.yaml`: the default job with three training
# seeds — each trained, the best on its validation score shipped on to export and the firmware,
# every one evaluated on the full suite (the multi-seed table of the report).
train_config: configs/train/ppo.yaml
env_config: null
seeds: 20
train_seeds: [0, 1, 2]
from_shipped: false
workers: null
qat: null
quick:
  seeds: 1
  episode_duration_s: 6.0
  train:
    total_timesteps: 4096
    n_envs: 2
    ppo: {n_steps: 512, batch_size: 256, n_epochs: 2}
    behaviour_cloning: {episodes: 7, epochs: 5, dagger_iterations: 1, critic_warmup_steps: 0}
    eval: {interval_steps: 100000, seeds: 1, final_seeds: 1, finalists: 1}
    checkpoint_interval_steps: 100000
