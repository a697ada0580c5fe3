# `sonarfollow run --config configs/run/three_seeds_long.yaml`: three_seeds.yaml with the longer
# budget (configs/train/ppo_long.yaml: 3.0 M steps, the ramp over 1.5 M), measured against the
# default in the README (Results).
train_config: configs/train/ppo_long.yaml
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
    eval: {interval_steps: 100000, seeds: 1, final_seeds: 1}
    checkpoint_interval_steps: 100000
