"""The real firmware binary on a simulated ATmega328P, in closed loop with the world: every
board of the contract (its own pins, driver and timers, read back by its own harness)."""

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.contract import BOARDS, InputState
from sonarfollow.agents.firmware_agent import FirmwareAgent
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.agents.firmware_host import CSPath
from sonarfollow.export.quantize import forward_int
from tests.firmware.conftest import make_firmware

SHORT = {"episode": {"duration_s": 6.0}}


def _reference_pwm(q, telemetry):
    """Replay the firmware's own readings through the NumPy int8 reference."""
    state = InputState(q.inputs)
    prev = (0, 0)
    checked = 0
    for t in telemetry:
        state.push(tuple(tk if st == 0 else 0 for tk, st in zip(t.ticks, t.status)))
        if t.mode == 0:
            ref = forward_int(q, state.firmware_inputs(prev))[0]
            assert tuple(int(v) for v in ref) == t.pwm, f"period {t.seq}: firmware {t.pwm}, reference {tuple(ref)}"
            checked += 1
        prev = t.pwm
    return checked


EVERY_BOARD = pytest.mark.parametrize("board", sorted(BOARDS))


@EVERY_BOARD
def test_firmware_commands_equal_the_int8_reference(board, policy_export, board_policy_elf):
    q, _ = policy_export
    env = SonarFollowEnv(load_env_config(overrides=SHORT))
    agent = FirmwareAgent(env.cfg, elf=board_policy_elf(board))
    assert agent.board == board
    for scenario, seed in (("s_curve", 1), ("stop_and_go", 2)):
        run_episode(agent, env, scenario, seed)
        assert "selftest=ok" in agent.boot and f"board={board}" in agent.boot
        assert _reference_pwm(q, agent.telemetry) >= 90
        cycles = [t.infer_cycles for t in agent.telemetry if t.mode == 0]
        steps = [t.step_cycles for t in agent.telemetry if t.mode == 0]
        # the command computed in a period is the one applied at the next period's start
        assert [t.pwm for t in agent.telemetry[:-1]] == agent.motors[1:len(agent.telemetry)]
        assert agent.motors[0] == (0, 0)  # motors off from reset until the first reading
        print(f"{scenario}: inference {int(np.median(cycles))} cycles, control step {int(np.median(steps))} cycles")
    agent.close()


@EVERY_BOARD
def test_silent_sonars_stop_the_motors_in_time(board, board_policy_elf):
    env = SonarFollowEnv(load_env_config(overrides=SHORT), scenario="cruise")
    agent = FirmwareAgent(env.cfg, elf=board_policy_elf(board), silent_after_s=2.0)
    ep = run_episode(agent, env, "cruise", 5)
    tel = agent.telemetry
    agent.close()
    moving = [t for t in tel if t.seq < 30 and t.mode == 0 and t.pwm != (0, 0)]
    assert moving, "the policy never drove before the sonars went silent"
    silent = [t for t in tel if t.status == (2, 2)]
    first_silent = silent[0].seq
    stopped = [t for t in tel if t.seq >= first_silent + 5]  # 300 ms = 5 periods of 60 ms
    assert stopped and all(t.pwm == (0, 0) and t.mode == 2 for t in stopped)
    assert ep.trace["dl"][-1] == 0 and ep.trace["dr"][-1] == 0


@EVERY_BOARD
def test_a_wrong_model_fails_its_self_test_and_never_drives(board, policy_export, tmp_path):
    _, header = policy_export
    text = header.read_text()
    start = text.index("sf_golden_out")
    brace = text.index("{", start) + 1
    first = text.index(",", brace)
    value = int(text[brace:first].strip())
    bad = tmp_path / "sf_policy_data.h"
    bad.write_text(text[:brace] + f"\n    {value + 1}" + text[first:])
    elf = make_firmware(tmp_path / "fw", f"POLICY={bad}", f"BOARD={board}")
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 1.5}}))
    agent = FirmwareAgent(env.cfg, elf=elf)
    ep = run_episode(agent, env, "cruise", 0)
    agent.close()
    assert "selftest=FAIL" in agent.boot
    assert all(t.pwm == (0, 0) and t.mode == 4 for t in agent.telemetry)
    assert max(abs(v) for v in ep.trace["dl"] + ep.trace["dr"]) == 0


@EVERY_BOARD
def test_integer_s_path_firmware_follows_a_cruise(board, tmp_path):
    elf = make_firmware(tmp_path / "spath", "CONTROLLER=spath", f"BOARD={board}")
    cfg = load_env_config(overrides={"episode": {"duration_s": 15.0}, "sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}})
    env = SonarFollowEnv(cfg)
    agent = FirmwareAgent(env.cfg, elf=elf)
    ep = run_episode(agent, env, "cruise", 3)
    agent.close()
    assert "ctrl=s-path" in agent.boot
    # the AVR build computes what the host build of the same C computes, period by period
    host = CSPath()
    run = [t for t in agent.telemetry if t.mode == 0]
    for t in run:
        ticks = [tk if st == 0 else 0 for tk, st in zip(t.ticks, t.status)]
        assert host.step(*ticks) == t.pwm, f"period {t.seq}"
    assert len(run) >= 240
    assert not ep.collision
    gaps = np.array(ep.trace["gap"][100:])
    assert np.all(np.array(ep.trace["visible"])), "lost the leader"
    assert np.sqrt(np.mean((gaps - 0.5) ** 2)) < 0.2


@EVERY_BOARD
def test_watchdog_resets_a_hung_loop_and_the_motors_stop(board, tmp_path):
    elf = make_firmware(tmp_path / "hang", "EXTRA_DEFS=-DSF_TEST_HANG_AT_PERIOD=20", f"BOARD={board}")
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 3.0}}), scenario="cruise")
    agent = FirmwareAgent(env.cfg, elf=elf)
    run_episode(agent, env, "cruise", 4)
    agent.close()
    assert len(agent.boots) >= 2 and "reset=power-on" in agent.boots[0] and "reset=watchdog" in agent.boots[1]
    seqs = [t.seq for t in agent.telemetry]
    restart = seqs.index(0, 1)  # telemetry starts over after the reset
    assert seqs[restart - 1] == 19
    assert any(t.pwm != (0, 0) for t in agent.telemetry[:restart])
    assert agent.motors[agent.boot_at[1]] == (0, 0)  # after the reset: off until the first reading
