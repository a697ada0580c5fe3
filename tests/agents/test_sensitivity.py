"""``sonarfollow sensitivity``: one randomised range at a time, on common random numbers."""

import dataclasses

import numpy as np
import pytest

from sonarfollow.agents import sensitivity as sens
from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.envs.robustness import robust_config
from sonarfollow.envs.world import draw_randomization

FIELD = {"mass_frac": "mass_scale", "friction_frac": "friction_scale", "traction_frac": "traction_scale",
         "motor_constant_frac": "motor_constant_scale", "resistance_frac": "resistance_scale",
         "gearbox_friction_frac": "gearbox_scale", "rotor_inertia_frac": "rotor_scale", "battery_v": "battery_v",
         "battery_internal_resistance_ohm": "battery_r_ohm", "deadband_duty": "deadband_duty", "coast_prob": "coast",
         "beam_width_frac": "beam_scale", "max_incidence_deg": "max_incidence_deg",
         "corner_echo_range_m": "corner_echo_range_m", "sonar_noise_std_m": "sonar_noise_std_m",
         "mount_yaw_deg": "mount_yaw_rad", "mount_offset_m": "mount_offset_m", "temperature_c": "temperature_c",
         "actuation_delay_s": None}
"""Range key → the episode parameter it draws (None: the latency jitter, drawn per period)."""


def _params(cfg, seed):
    return dataclasses.asdict(draw_randomization(cfg, np.random.default_rng(seed)))


def test_every_range_the_randomised_world_spreads_is_a_row():
    cfg = load_env_config()
    spread = sens.spread_ranges(cfg, robust_config(cfg))
    assert set(spread) == set(FIELD)  # a new range must be mapped here (and is a row by default)
    rows = sens.worlds(cfg)
    assert list(rows) == ["none", *spread, "all"]


def test_a_row_differs_from_none_by_its_own_parameter_alone_at_the_full_worlds_value():
    cfg = load_env_config()
    rows = sens.worlds(cfg)
    nominal = dataclasses.asdict(draw_randomization(cfg, np.random.default_rng(0)))
    for seed in range(5):
        none, full = _params(rows["none"], seed), _params(rows["all"], seed)
        assert {k: v for k, v in none.items() if k != "nominal"} == {k: v for k, v in nominal.items() if k != "nominal"}
        for key, field in FIELD.items():
            row = _params(rows[key], seed)
            changed = {k for k in row if row[k] != none[k]}
            assert changed <= ({field} if field else set()), (key, changed)
            if field:
                assert row[field] == full[field], key


def test_an_unknown_range_or_bad_seed_count_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"'mass' is not a range randomized.yaml spreads; those are: mass_frac"):
        sens.worlds(load_env_config(), ["mass"])
    with pytest.raises(ConfigError, match=r"seeds must be an integer in 1..100"):
        sens.sensitivity("s-path", seeds=101)


def test_the_paired_change_is_the_mean_difference_with_an_interval_around_it():
    ref = np.zeros(40)
    assert sens.paired_change(ref, ref) == (0.0, (0.0, 0.0))
    x = ref.copy()
    x[:4] = 1.0
    mean, (lo, hi) = sens.paired_change(x, ref)
    assert mean == pytest.approx(0.1) and 0.0 <= lo < 0.1 < hi <= 0.3


def test_the_command_runs_the_rows_on_the_same_seeds_and_reports(tmp_path, capsys):
    out = tmp_path / "sens.json"
    assert sens.main("s-path", 1, 1, str(out), keys="mass_frac,beam_width_frac") == 0
    text = capsys.readouterr().out
    assert "| none |" in text and "| beam_width_frac | 0.2 |" in text and "Target lost per scenario" in text
    import json

    data = json.load(open(out))
    assert data["checked"]["seed_base"] == sens.SENSITIVITY_SEED_BASE
    rows = data["rows"]
    assert list(rows) == ["none", "mass_frac", "beam_width_frac", "all"]
    assert rows["none"]["lost_change"] == 0.0 and rows["none"]["episodes"] == 9
    for r in rows.values():
        assert r["lost_change"] == pytest.approx(r["lost_rate"] - rows["none"]["lost_rate"])
