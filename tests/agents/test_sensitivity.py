"""``sonarfollow sensitivity``: one randomised range at a time, on common random numbers."""

import dataclasses
import json

import numpy as np
import pytest

from sonarfollow.evaluation import sensitivity as sens
from sonarfollow.envs.config import SCENARIOS, ConfigError, load_env_config
from sonarfollow.envs.robustness import off_ranges, robust_config, with_ranges
from sonarfollow.envs.world import World, draw_randomization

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
    assert rows["all"] == robust_config(cfg)  # what `evaluate --robustness` runs


def test_leave_one_out_rows_draw_every_range_but_their_own():
    cfg = load_env_config()
    rows = sens.worlds(cfg, ["mass_frac", "beam_width_frac"], leave_out=True)
    assert list(rows) == ["all", "all but mass_frac", "all but beam_width_frac", "none"]
    full, none = _params(rows["all"], 4), _params(rows["none"], 4)
    for key in ("mass_frac", "beam_width_frac"):
        row = _params(rows[f"all but {key}"], 4)
        assert {k for k in row if row[k] != full[k]} == {FIELD[key]}
        assert row[FIELD[key]] == none[FIELD[key]]


def test_the_groups_split_the_spread_ranges_between_drive_and_sensing():
    cfg = load_env_config()
    rows = sens.worlds(cfg, groups=True)
    assert list(rows) == ["none", "drive and floor", "sensing", "all"]
    full, none = _params(rows["all"], 6), _params(rows["none"], 6)
    sensing = {FIELD[k] for k in sens.SENSING}
    for name, drawn in (("sensing", sensing), ("drive and floor", {f for f in FIELD.values() if f} - sensing)):
        row = _params(rows[name], 6)
        assert all(row[f] == (full[f] if f in drawn else none[f]) for f in FIELD.values() if f), name
    with pytest.raises(ConfigError, match="--groups draws fixed groups"):
        sens.worlds(cfg, ["mass_frac"], groups=True)


def test_off_ranges_leave_a_partial_configs_own_values():
    cfg = load_env_config(overrides={"sonar": {"noise_std_m": 0.02, "temperature_c": 30.0},
                                     "motor": {"side_constant_scale": [1.05, 0.95]}})
    off = with_ranges(robust_config(cfg), off_ranges(cfg))
    p = draw_randomization(off, np.random.default_rng(3))
    assert p.sonar_noise_std_m == 0.02 and p.temperature_c == 30.0 and p.motor_constant_scale == (1.05, 0.95)
    assert {k: v for k, v in dataclasses.asdict(p).items() if k != "nominal"} == \
        {k: v for k, v in _params(cfg, 3).items() if k != "nominal"}


def test_every_row_makes_the_same_draws_period_by_period():
    """Common random numbers hold through the episode, not only in its parameters: after some
    periods every row's stream is where the reference's is (the latency jitter included)."""
    cfg = load_env_config()
    rows = sens.worlds(cfg) | sens.worlds(cfg, leave_out=True) | sens.worlds(cfg, groups=True)
    for scenario in ("sharp_turn", "absent_then_appearing", "room_clutter"):
        states = {}
        for name, row in rows.items():
            rng = np.random.default_rng(11)
            world = World(row, rng, scenario)
            for k in range(40):
                world.step_period(0.5, 0.3 + 0.01 * (k % 5))
            states[name] = rng.bit_generator.state["state"]
        assert all(v == states["none"] for v in states.values()), \
            (scenario, [k for k, v in states.items() if v != states["none"]])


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
            # the floor's grip moves the friction that follows it (the same rubber on the same floor)
            allowed = {field, "friction_scale"} if key == "traction_frac" else ({field} if field else set())
            assert changed <= allowed, (key, changed)
            if field and key != "friction_frac":  # friction alone: relative to a nominal traction
                assert row[field] == full[field], key


def test_an_unknown_range_or_bad_seed_count_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"'mass' is not a range randomized.yaml spreads; those are: mass_frac"):
        sens.worlds(load_env_config(), ["mass"])
    with pytest.raises(ConfigError, match=r"'a', 'b' are not ranges"):
        sens.worlds(load_env_config(), ["a", "b"])
    with pytest.raises(ConfigError, match=r"no range named"):
        sens.main("s-path", 1, 1, None, keys=",")
    with pytest.raises(ConfigError, match=r"seeds must be an integer in 1..100"):
        sens.sensitivity("s-path", seeds=101)


def test_the_sign_test_and_holms_adjustment_give_their_textbook_values():
    assert sens.sign_test(0, 0) == 1.0
    assert sens.sign_test(4, 0) == pytest.approx(0.125) and sens.sign_test(0, 4) == pytest.approx(0.125)
    assert sens.sign_test(6, 0) == pytest.approx(0.03125)
    assert sens.sign_test(5, 5) == 1.0
    assert sens.sign_test(600, 600) == 1.0 and sens.sign_test(1200, 0) == 0.0  # big counts: no overflow
    assert sens.holm({"a": 0.01, "b": 0.04, "c": 0.03}) == pytest.approx({"a": 0.03, "c": 0.06, "b": 0.06})


@pytest.mark.slow
def test_the_command_runs_the_rows_on_the_same_seeds_and_reports(tmp_path, capsys):
    out = tmp_path / "sens.json"
    assert sens.main("s-path", 1, 1, str(out), keys="mass_frac,beam_width_frac") == 0
    text = capsys.readouterr().out
    assert "| none |" in text and "| beam_width_frac | 0.2 |" in text and "Echo lost per scenario" in text
    data = json.load(open(out))
    assert data["checked"]["seed_base"] == sens.SENSITIVITY_SEED_BASE
    rows = data["rows"]
    assert list(rows) == ["none", "mass_frac", "beam_width_frac", "all"]
    none = {tuple(x) for x in rows["none"]["lost_episodes"]}
    for name, r in rows.items():
        assert r["episodes"] == 9 and set(r["by_scenario"]) == set(SCENARIOS)
        lost = {tuple(x) for x in r["lost_episodes"]}
        assert all(seed - sens.SENSITIVITY_SEED_BASE < 1000 * len(SCENARIOS) for _, seed in lost)
        assert (r["lost_more"], r["lost_fewer"]) == (len(lost - none), len(none - lost)), name
        assert r["lost_rate"] == pytest.approx(len(lost) / 9)
    assert rows["none"]["lost_p_holm"] is None and rows["all"]["lost_p_holm"] >= rows["all"]["lost_p"]


@pytest.mark.slow
def test_leave_out_compares_with_the_whole_world_and_names_the_range_left_out(tmp_path, capsys):
    out = tmp_path / "lo.json"
    assert sens.main("s-path", 1, 1, str(out), keys="mass_frac", leave_out=True) == 0
    assert "every randomised range but one" in capsys.readouterr().out
    data = json.load(open(out))
    rows = data["rows"]
    assert data["checked"]["leave_out"] is True and list(rows) == ["all", "all but mass_frac", "none"]
    assert rows["all"]["lost_p_holm"] is None and rows["all"]["lost_more"] == rows["all"]["lost_fewer"] == 0
    assert rows["all but mass_frac"]["range"] == 0.2
    full = {tuple(x) for x in rows["all"]["lost_episodes"]}
    for name in ("all but mass_frac", "none"):
        lost = {tuple(x) for x in rows[name]["lost_episodes"]}
        assert (rows[name]["lost_more"], rows[name]["lost_fewer"]) == (len(lost - full), len(full - lost))
