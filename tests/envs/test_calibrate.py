"""The calibration recipe recovers the parameters of a simulated robot from its own logs."""

import numpy as np
import pytest
import yaml

from sonarfollow.telemetry.calibrate import Log, fit_spin, fit_step_response, simulate_log, to_yaml
from sonarfollow.envs.config import load_env_config

TRUE = {"motor": {"back_emf_v_s_per_rad": 0.0195, "torque_constant_nm_per_a": 0.0195, "resistance_ohm": 4.2,
                  "gearbox_friction_nm": 0.05, "battery_internal_resistance_ohm": 0.3, "deadband_duty": 0.0},
        "robot": {"mu_lateral": 0.5},
        "timing": {"physics_dt_s": 0.001}}  # the "real" robot: finely integrated (continuous time)


def test_fit_recovers_the_drive_and_friction_of_a_simulated_robot():
    real = load_env_config(overrides=TRUE)
    steps = [simulate_log(real, (d, d), 2.0) for d in (0.3, 0.45, 0.6)]
    motor = fit_step_response(steps, load_env_config())  # the nominal config: mass, geometry, inertias
    m = TRUE["motor"]
    assert motor["back_emf_v_s_per_rad"] == pytest.approx(m["back_emf_v_s_per_rad"], rel=0.02)
    assert motor["resistance_ohm"] == pytest.approx(m["resistance_ohm"], rel=0.05)
    assert motor["gearbox_friction_nm"] == pytest.approx(m["gearbox_friction_nm"], rel=0.1)
    spins = [simulate_log(real, (-d, d), 3.0) for d in (0.5, 0.7, 0.9)]
    mu = fit_spin(spins, load_env_config(), motor)["mu_lateral"]
    assert mu == pytest.approx(0.5, rel=0.05)
    text = to_yaml({**motor, "mu_lateral": mu})
    fitted = load_env_config(overrides=yaml.safe_load(text))  # a valid partial env YAML
    assert fitted.robot.mu_lateral == pytest.approx(mu)


def test_bad_logs_are_refused():
    with pytest.raises(ValueError, match="duty must have shape"):
        Log(np.arange(4.0), np.zeros((4, 3)), np.ones(4), np.zeros((4, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        Log(np.arange(4.0), np.zeros((4, 2)), np.array([1, np.nan, 1, 1.0]), np.zeros((4, 2)), np.zeros(4))
    still = Log(np.arange(4.0), np.zeros((4, 2)), np.ones(4), np.zeros((4, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="too few samples"):
        fit_step_response([still], load_env_config())
