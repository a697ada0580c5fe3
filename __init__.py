"""sonarfollow: follow a robot with two ultrasonic sensors — simulation, agents, int8 export and
Arduino Uno firmware. Importing the package registers ``SonarFollow-v0`` with Gymnasium."""

__version__ = "0.1.0"

from sonarfollow import envs as _envs  # noqa: E402,F401  (registers the env)
