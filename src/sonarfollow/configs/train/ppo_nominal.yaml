# PPO in the nominal world only: no domain randomisation (a partial YAML over ppo.yaml).
# The reference of the sim-to-real comparison (README): a policy trained with the default
# randomisation should lose little of this one's nominal figures.
# `sonarfollow train --config configs/train/ppo_nominal.yaml --seeds 0,1,2`
schema_version: 2
env_config: null             # configs/env/default.yaml as it is: randomisation off
