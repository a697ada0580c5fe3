"""sonarfollow: follow a robot with two ultrasonic sensors — simulation, agents, int8 export and
Arduino Uno firmware. Importing the package registers ``SonarFollow-v0`` with Gymnasium when
Gymnasium is installed (the world itself needs neither Gymnasium nor any YAML)."""

__version__ = "0.1.0"

try:
    import gymnasium as _gymnasium  # noqa: F401
except ImportError:  # the plain world (sonarfollow.envs.world) works without it
    pass
else:
    from sonarfollow.envs import register_envs as _register

    _register()
