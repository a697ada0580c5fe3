# PPO on the mix from the first step, without the ramp (a partial YAML over ppo.yaml): the
# default before the ramp, kept to reproduce the README's comparison.
# `sonarfollow train --config configs/train/ppo_mix.yaml --seeds 0,1,2`
schema_version: 2
nominal_ramp_steps: 0
