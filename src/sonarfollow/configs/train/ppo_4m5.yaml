# PPO for 4.5 M steps, the randomisation phased in over 2.25 M (a partial YAML over ppo.yaml):
# the 2.0 M -> 3.0 M step improved both worlds on validation seeds; this asks whether 1.5 M more
# steps does again. `sonarfollow train --config configs/train/ppo_4m5.yaml --seeds 0,1,2`.
schema_version: 2
total_timesteps: 4500000
nominal_ramp_steps: 2250000
