import numpy as np
import pytest

import sonarfollow  # noqa: F401  (registers the env)
from sonarfollow.envs.config import load_env_config

QUIET_SONAR = {"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}}


@pytest.fixture
def quiet_cfg():
    """Default config with every random sonar effect off."""
    return load_env_config(overrides=QUIET_SONAR)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
