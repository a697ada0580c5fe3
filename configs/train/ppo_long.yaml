# A longer budget with a longer ramp (a partial YAML over ppo.yaml): 3.0 M steps, the
# randomisation phased in over the first 1.5 M. Measured against the default in the README
# (Results): better on nominal validation seeds, not on randomised ones, for 1.5x the time.
# `sonarfollow train --config configs/train/ppo_long.yaml --seeds 0,1,2`
schema_version: 2
total_timesteps: 3000000
nominal_ramp_steps: 1500000
