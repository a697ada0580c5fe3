# PPO on the mix from the first step, without the ramp (a partial YAML over ppo.yaml): the
# default before the ramp — 2.0 M steps, the periodic evaluation's best kept (no finalists) —
# kept to reproduce the README's comparison (runs/final5, whose seed 2 was shipped before).
# `sonarfollow train --config configs/train/ppo_mix.yaml --seeds 0,1,2`
schema_version: 2
total_timesteps: 2000000
nominal_ramp_steps: 0
eval: {finalists: 1}
