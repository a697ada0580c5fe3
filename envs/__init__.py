"""The simulated world and the ``SonarFollow-v0`` Gymnasium environment."""

from gymnasium.envs.registration import register, registry

from sonarfollow.envs.config import load_env_config

ENV_ID = "SonarFollow-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="sonarfollow.envs.sonar_follow:SonarFollowEnv",
        max_episode_steps=load_env_config().max_episode_steps,
    )
