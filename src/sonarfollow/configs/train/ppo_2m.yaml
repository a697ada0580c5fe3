# The default before this one (a partial YAML over ppo.yaml): 2.0 M steps, the randomisation
# phased in over the first 1 M; measured against the default in the README (Results): below it on
# validation seeds in both worlds over five seeds. `sonarfollow train --config configs/train/ppo_2m.yaml --seeds 0,1,2`
schema_version: 2
total_timesteps: 2000000
nominal_ramp_steps: 1000000
