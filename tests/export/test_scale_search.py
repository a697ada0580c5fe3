"""Calibration options and the clip-point search: errors named, the search deterministic and
never worse on what it scores, better on observations it did not see."""

import numpy as np
import pytest

from sonarfollow.contract import PWM_MAX, ObservationSpec
from sonarfollow.export.quantize import calibrate, calibration_observations, forward_int, quantize
from sonarfollow.export.quantize import search_clip_points


def _duty_err(actor, q, obs):
    return float(np.mean(np.abs(np.clip(actor.forward(obs), -1, 1) - forward_int(q, q.inputs.ints_from_obs(obs)) / PWM_MAX)))


@pytest.mark.slow
def test_search_lowers_the_duty_error_and_is_deterministic(actor, calib, env_cfg):
    spec = ObservationSpec.from_env(env_cfg)
    report = {}
    a = search_clip_points(actor, spec, calib, report=report)
    b = search_clip_points(actor, spec, calib)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert report["mse_after"] < report["mse_before"]
    assert all(1.0 <= g < 2.0 for layer in report["gains"] for g in layer)
    held_out = calibration_observations(actor, env_cfg, episodes_per_scenario=1, seed=950_000)
    plain = quantize(actor, spec, calib, search_scales=False)
    searched = quantize(actor, spec, calib, search_scales=True)
    e0, e1 = _duty_err(actor, plain, held_out), _duty_err(actor, searched, held_out)
    print(f"held-out mean duty error: calibrated max {e0:.4f}, searched {e1:.4f}")
    assert e1 < e0


def test_percentile_clipping_lowers_clip_points(actor, calib):
    full = calibrate(actor, calib)
    p99 = calibrate(actor, calib, percentile=99.0)
    assert all(np.all(b <= a) for a, b in zip(full, p99)) and any(np.any(b < a) for a, b in zip(full, p99))
    with pytest.raises(ValueError, match="percentile 120"):
        calibrate(actor, calib, percentile=120)
    with pytest.raises(ValueError, match="non-empty"):
        calibrate(actor, calib[:0])


def test_calibration_domains(actor, env_cfg):
    nominal = calibration_observations(actor, env_cfg, episodes_per_scenario=1, domains="nominal")
    randomized = calibration_observations(actor, env_cfg, episodes_per_scenario=1, domains="randomized")
    assert nominal.shape[1] == randomized.shape[1] and not np.array_equal(nominal[:200], randomized[:200])
    with pytest.raises(ValueError, match="calibration domains 'dr'"):
        calibration_observations(actor, env_cfg, domains="dr")


def test_act_max_is_checked(actor, calib, env_cfg):
    with pytest.raises(ValueError, match="act_max"):
        quantize(actor, ObservationSpec.from_env(env_cfg), calib, act_max=[np.ones(3)])


@pytest.mark.slow
def test_search_scores_against_a_given_target(actor, calib, env_cfg):
    """``target``: the duty the integer model should track (the trained policy's, for a
    fine-tuned copy); its own duty as target is the default, and a wrong shape is refused."""
    spec = ObservationSpec.from_env(env_cfg)
    own = search_clip_points(actor, spec, calib)
    same = search_clip_points(actor, spec, calib, target=np.clip(actor.forward(calib), -1, 1))
    assert all(np.array_equal(x, y) for x, y in zip(own, same))
    report = {}
    other = np.clip(actor.forward(calib) * 0.5, -1, 1)
    search_clip_points(actor, spec, calib, report=report, target=other)
    assert report["mse_after"] <= report["mse_before"]
    with pytest.raises(ValueError, match="target"):
        search_clip_points(actor, spec, calib, target=other[:10])
