# `sonarfollow run --config configs/run/three_seeds_mix.yaml`: three_seeds.yaml with the mix from the
# first step (configs/train/ppo_mix.yaml: no ramp), the default training before the ramp. It
# reproduces runs/final5, whose seed 2 was the shipped policy until this round (README, Results).
train_config: configs/train/ppo_mix.yaml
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
