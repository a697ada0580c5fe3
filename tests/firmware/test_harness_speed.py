"""The harness lets a sleeping AVR fast-forward to its next timer — also after a watchdog reset
(simavr re-arms its per-cycle INT0/INT1 level poll at every reset) — and the firmware agent
works from a process pool, one harness per worker."""

import pytest

from sonarfollow.evaluation.evaluate import run_episode, run_suite
from sonarfollow.agents.firmware_agent import DEFAULT_ELF, FirmwareAgent, ensure_firmware, parse_summary
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from tests.firmware.conftest import make_firmware, run_harness

# With simavr's level poll active a sleeping step advances 2 cycles; fast-forwarding, a step
# runs to the next Timer0/Timer2 event (about 60 cycles on average with these timers).
MIN_CYCLES_PER_SLEEP_STEP = 20


def test_a_sleeping_cpu_fast_forwards(harness, policy_elf):
    out, s = run_harness(harness, policy_elf, 2.0)
    assert s["resets"] == 1 and s["cycle"] >= 2 * 16_000_000
    assert s["sleep_steps"] > 0 and s["sleep_cycles"] > 0.8 * s["cycle"], "the CPU should sleep most of the time"
    assert s["sleep_cycles"] / s["sleep_steps"] > MIN_CYCLES_PER_SLEEP_STEP, s
    assert out.count("\nT ") >= 30  # it ran the control loop all along


def test_fast_forward_survives_a_watchdog_reset(harness, tmp_path):
    elf = make_firmware(tmp_path / "hang", "EXTRA_DEFS=-DSF_TEST_HANG_AT_PERIOD=20")
    out, s = run_harness(harness, elf, 2.5)
    assert "reset=watchdog" in out and s["resets"] >= 2
    # the counts are since the last reset, i.e. of a boot after the watchdog's reset
    assert s["sleep_steps"] > 0 and s["sleep_cycles"] / s["sleep_steps"] > MIN_CYCLES_PER_SLEEP_STEP, s


def test_the_agent_reports_the_harness_summary(harness, policy_elf):
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 1.2}}))
    agent = FirmwareAgent(env.cfg, elf=policy_elf)
    ep = run_episode(agent, env, "cruise", 0)
    agent.close()
    s = agent.run_summary
    assert s["resets"] == 1 and s["state"] in (2, 3)  # running or asleep when the world hung up
    # the world hung up after its last period: the harness saw every period and not much more
    assert abs(s["cycle"] / 16e6 - ep.steps * env.cfg.timing.control_period_s) < 0.1


def test_parse_summary_takes_the_last_line_and_tolerates_none():
    assert parse_summary("") == {}
    text = ("simavr noise\nharness: stopped (state 3) at cycle 10; resets 1; steps 5, asleep 2 for 8 cycles\n"
            "harness: stopped (state 2) at cycle 20; resets 2; steps 6, asleep 3 for 9 cycles\n")
    assert parse_summary(text) == {"state": 2, "cycle": 20, "resets": 2, "steps": 6, "sleep_steps": 3,
                                   "sleep_cycles": 9}


@pytest.mark.parametrize("workers", [2])
def test_firmware_agent_in_a_process_pool_matches_serial(harness, workers):
    """Same episodes, same results, whether the suite runs in this process or in a pool
    (each worker starts its own harness per episode)."""
    ensure_firmware(DEFAULT_ELF)
    cfg = load_env_config(overrides={"episode": {"duration_s": 0.6, "scenarios": ["cruise", "s_curve"]}})
    # run_suite runs serially below 8 jobs: 2 scenarios x 4 seeds is the smallest pooled suite
    serial = run_suite("firmware", cfg, seeds=4, workers=1, progress=False)
    pooled = run_suite("firmware", cfg, seeds=4, workers=workers, progress=False)
    assert [(e.scenario, e.seed) for e in pooled] == [(e.scenario, e.seed) for e in serial]
    for a, b in zip(serial, pooled):
        assert a.trace == b.trace and a.extra == b.extra
