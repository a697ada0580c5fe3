import signal

import numpy as np
import pytest

import sonarfollow  # noqa: F401  (registers the env)
from sonarfollow.envs.config import load_env_config

QUIET_SONAR = {"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}}

# A suite started in the background of a non-interactive shell (`pytest &`, `nohup`) inherits
# SIGINT ignored, and so does every command it starts: Python then never raises KeyboardInterrupt
# there, and the Ctrl-C tests (test_hygiene, test_telemetry) wait on a process that cannot hear
# them. The suite and its children get what a terminal gives them.
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _post_training_quantisation_unless_marked(request, monkeypatch):
    """Tests export with post-training quantisation: quantisation-aware fine-tuning (the
    product's default, ~60 s of rollouts per export) is tested on its own
    (tests/export/test_qat.py) and, as the default, by the tests marked ``default_qat``."""
    if request.node.get_closest_marker("default_qat") is None:
        from sonarfollow.export import qat

        monkeypatch.setattr(qat, "DEFAULT_QAT", False)


@pytest.fixture
def quiet_cfg():
    """Default config with every random sonar effect off."""
    return load_env_config(overrides=QUIET_SONAR)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def pytest_collection_modifyitems(config, items):
    """Every test under tests/firmware/ builds or runs the AVR firmware: marked ``firmware``
    (``make test-fast`` leaves those out with ``slow`` and ``core``)."""
    for item in items:
        if "firmware" in item.path.parent.name:
            item.add_marker(pytest.mark.firmware)
