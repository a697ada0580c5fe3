"""Controllers for SonarFollow-v0: the analytic S-path baseline, PPO policies, the evaluation
suite and the firmware-in-the-loop agent."""
