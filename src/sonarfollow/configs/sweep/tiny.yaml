# The issue's tiny sweep: 6 trials x 20k steps, a first look at the machinery (a few minutes
# per worker). `sonarfollow sweep --config configs/sweep/tiny.yaml`
trials: 6
seed: 0
budget_steps: 20000
overrides:
  n_envs: 2
  ppo: {n_steps: 512, batch_size: 256}
  behaviour_cloning: {episodes: 7, epochs: 10, dagger_iterations: 1, critic_warmup_steps: 5000}
  eval: {interval_steps: 5000, seeds: 1, final_seeds: 1}
  checkpoint_interval_steps: 5000
sampler: {kind: tpe, startup_trials: 3}
pruner: {kind: median, startup_trials: 3, warmup_steps: 5000}
workers: {heartbeat_s: 5, grace_s: 20}
final_report: false
space:
  ppo.learning_rate: {low: 1.0e-5, high: 3.0e-4, log: true}
  ppo.n_epochs: {low: 3, high: 8}
  env.reward.search: {choices: [0.1, 0.3, 0.5]}
