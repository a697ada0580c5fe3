# PPO with the randomisation phased in (a partial YAML over ppo.yaml): the share of nominal
# episodes falls from 1 at the start to the mix's 0.25 at 1 M steps, then stays there.
# `sonarfollow train --config configs/train/ppo_ramp.yaml --seeds 0,1,2`
schema_version: 2
nominal_ramp_steps: 1000000
