"""The firmware builds with Debian's toolchain and fits the Uno with room to spare."""

import re
import subprocess
import sys

import pytest

from sonarfollow.agents.firmware_agent import FIRMWARE_DIR
from sonarfollow.contract import UNO
from tests.firmware.conftest import make_firmware, spath_params, sram_of

GOAL = (UNO.firmware_flash_goal_b, UNO.firmware_sram_goal_b)

SIZE = re.compile(r"flash (\d+) B of \d+ .*static SRAM (\d+) B")


def _sizes(elf):
    out = subprocess.run([sys.executable, str(FIRMWARE_DIR / "tools" / "size.py"), str(elf), "--flash-limit",
                          str(UNO.flash_b), "--sram-limit", str(UNO.sram_b), "--flash-goal", str(GOAL[0]),
                          "--sram-goal", str(GOAL[1])],
                         capture_output=True, text=True, check=True).stdout
    m = SIZE.search(out)
    return int(m.group(1)), int(m.group(2))


def test_policy_build_meets_the_goal(policy_elf):
    flash, sram = _sizes(policy_elf)
    print(f"policy build: {flash} B flash, {sram} B static SRAM")
    assert flash <= GOAL[0] and sram <= GOAL[1]


def test_s_path_build_meets_the_goal(tmp_path):
    elf = make_firmware(tmp_path / "spath", "CONTROLLER=spath")
    flash, sram = _sizes(elf)
    print(f"s-path build: {flash} B flash, {sram} B static SRAM")
    assert flash <= GOAL[0] and sram <= GOAL[1]


def test_largest_actor_build_meets_the_goal(tmp_path, harness):
    """12->32->32->2, the largest actor of the default observation (agents/actor.py's width
    limit), builds within the flash and SRAM goals: the kernel's code size is budgeted here.
    Its static SRAM and deepest stack on the simulated chip stay within the SRAM goal too."""
    from sonarfollow.export.avrbench import random_model
    from sonarfollow.export.cgen import render_header

    q = random_model(12, (32, 32))
    header = tmp_path / "sf_policy_data.h"
    header.write_text(render_header(q, "test", q.source_digest, "<largest>"))
    elf = make_firmware(tmp_path / "largest", f"POLICY={header}")
    flash, sram = _sizes(elf)
    s = sram_of(harness, elf)
    print(f"12->32->32->2 build: {flash} B flash, {sram} B static SRAM, {s['stack_b']} B stack")
    assert flash <= GOAL[0] and sram <= GOAL[1]
    assert s["static_b"] == sram and sram + s["stack_b"] <= GOAL[1]


def test_size_check_fails_over_the_hard_limits(policy_elf):
    res = subprocess.run([sys.executable, str(FIRMWARE_DIR / "tools" / "size.py"), str(policy_elf), "--flash-limit",
                          "4000", "--sram-limit", str(UNO.sram_b), "--flash-goal", "4000", "--sram-goal", str(GOAL[1])],
                         capture_output=True, text=True)
    assert res.returncode == 1 and "exceeds" in res.stderr


def test_size_check_refuses_a_build_over_its_budget(policy_elf):
    flash, _ = _sizes(policy_elf)
    res = subprocess.run([sys.executable, str(FIRMWARE_DIR / "tools" / "size.py"), str(policy_elf), "--flash-limit",
                          str(UNO.flash_b), "--sram-limit", str(UNO.sram_b), "--flash-goal", str(GOAL[0]),
                          "--sram-goal", str(GOAL[1]), "--flash-budget", str(flash - 1), "--sram-budget", "1536"],
                         capture_output=True, text=True)
    assert res.returncode == 1 and f"exceeds the build's budget of {flash - 1} B" in res.stderr


def test_the_budgets_are_the_boards_limits_less_their_headroom():
    from sonarfollow.contract import BOARDS

    assert BOARDS["uno"].flash_budget_b == 29_000 and BOARDS["hercules"].flash_budget_b == 27_600
    assert UNO.sram_budget_b == 1_536


def test_a_policy_for_another_sonar_range_does_not_build(policy_export, tmp_path):
    _, header = policy_export
    bad = tmp_path / "sf_policy_data.h"
    bad.write_text(header.read_text().replace("#define SF_POLICY_MAX_TICKS 5800", "#define SF_POLICY_MAX_TICKS 6000"))
    with pytest.raises(AssertionError, match="another sonar range"):
        make_firmware(tmp_path / "bad", f"POLICY={bad}")


def test_s_path_parameters_match_the_python_configs():
    import math

    from sonarfollow.agents.s_path import load_s_path_config
    from sonarfollow.envs.config import load_env_config

    p = spath_params()
    sp, env = load_s_path_config(), load_env_config()
    assert p["BASELINE_MM"] == round(env.sonar.baseline_m * 1000)
    assert p["SAFETY_MM"] == round(env.reward.safety_distance_m * 1000)
    assert p["SPEED_GAIN_Q8"] == round(sp.speed_gain_per_s * 256)
    assert p["VMAX_MM_S"] == round(sp.max_speed_m_s * 1000)
    assert p["WMAX_MRAD_S"] == round(sp.max_yaw_rate_rad_s * 1000)
    assert p["TAN_HALF_CONE_Q10"] == round(math.tan(math.radians(env.sonar.cone_deg / 2 + sp.bearing_margin_deg)) * 1024)
    assert p["SINGLE_SIN_Q10"] == round(math.sin(math.radians(sp.single_echo_bearing_deg)) * 1024)
    assert p["SINGLE_COS_Q10"] == round(math.cos(math.radians(sp.single_echo_bearing_deg)) * 1024)
    assert p["PERIOD_MS"] == round(env.timing.control_period_s * 1000)
    search_v = env.reward.search_speed_m_s if sp.search_speed_m_s is None else sp.search_speed_m_s
    assert p["SEARCH_V_MM_S"] == round(search_v * 1000)
    assert p["SEARCH_K_MM"] == round(sp.path_gain * math.hypot(*sp.search_point_m) * 1000)
    assert p["HOLD_PERIODS"] == round(sp.hold_s / env.timing.control_period_s)
    assert (p["SEARCH_X_MM"], p["SEARCH_Y_MM"]) == tuple(round(v * 1000) for v in sp.search_point_m)
    assert p["HALF_TRACK_MM"] == round(env.robot.half_track_m * 1000)
    assert p["WHEEL_R_MM"] == round(env.robot.wheel_radius_m * 1000)
    assert sp.path_gain == 1.0, "sf_spath.c takes the path length k = the remaining distance (path_gain 1)"
    m = env.motor
    pwm_per_rad_s = 255 * m.gear_ratio * m.back_emf_v_s_per_rad / m.battery_v
    assert p["PWM_PER_RAD_S_Q8"] == round(pwm_per_rad_s * 256)
    assert p["TICK_UM"] == round(env.sonar.echo_tick_us / env.sonar.us_per_cm * 10 * 1000)
    # rolling feed-forward: the duty that holds the rolling resistance torque of one side
    tau_roll = env.robot.mu_rolling * env.robot.mass_kg * 9.81 * env.robot.wheel_radius_m / 2
    pwm_roll = 255 * m.resistance_ohm * tau_roll / (m.efficiency * m.gear_ratio * m.torque_constant_nm_per_a) / m.battery_v
    assert p["PWM_ROLL"] == round(pwm_roll)
