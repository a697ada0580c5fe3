"""The simulated world and the ``SonarFollow-v0`` Gymnasium environment.

Importing this package reads no configuration: the env truncates its own episodes at
``episode.duration_s`` (there is no registered TimeLimit to disagree with an override).
"""

ENV_ID = "SonarFollow-v0"
ENTRY_POINT = "sonarfollow.envs.sonar_follow:SonarFollowEnv"
VECTOR_ENTRY_POINT = "sonarfollow.envs.batch:SonarFollowVectorEnv"


def register_envs() -> None:
    """Register ``SonarFollow-v0`` with Gymnasium (idempotent), with its batched ``VectorEnv``
    for ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT)
