"""The stack's depth, measured on the simulated chip: the harness paints SRAM before the first
instruction and reports the gap no code ever wrote (``parse_summary``'s ``stack_b``)."""

import pytest

from sonarfollow.evaluation.evaluate import run_episode, write_results
from sonarfollow.agents.firmware_agent import FirmwareAgent, FirmwareError, parse_summary, summarise_stats
from sonarfollow.contract import UNO
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.common.jsonio import read_json
from tests.firmware.conftest import make_firmware, sram_of
from tests.firmware.test_build import GOAL, _sizes

DEEP = 400
"""Bytes of stack the fault-injection build (``SF_TEST_STACK_BYTES``) adds in the control loop."""
ISR_FRAME = 32
"""More than an interrupt handler of the firmware pushes (its return address, SREG and the
registers it uses)."""


@pytest.fixture(scope="module")
def spath_elf(tmp_path_factory):
    return make_firmware(tmp_path_factory.mktemp("fw-spath"), "CONTROLLER=spath")


@pytest.mark.parametrize("build", ["policy", "spath"])
def test_static_data_and_stack_fit_the_sram_goal(build, harness, policy_elf, spath_elf):
    """The painted gap's lower end is the static data avr-size counts (an independent check of
    the measurement), and static data plus the deepest stack stay within the project's SRAM
    goal: the goal holds with the stack counted too."""
    elf = policy_elf if build == "policy" else spath_elf
    s = sram_of(harness, elf)
    _, static = _sizes(elf)
    print(f"{build}: static {s['static_b']} B + stack {s['stack_b']} B; never written {s['sram_free']} B")
    assert s["sram_b"] == UNO.sram_b
    assert s["static_b"] == static
    assert s["static_b"] + s["sram_free"] + s["stack_b"] == UNO.sram_b
    assert 16 <= s["stack_b"]  # return addresses and the kernel's saved registers at the least
    assert s["static_b"] + s["stack_b"] <= GOAL[1] <= UNO.sram_budget_b


def test_a_deeper_stack_is_measured(harness, policy_export, policy_elf, tmp_path):
    """A build that puts DEEP bytes more on the stack in its control loop: the measured depth
    covers them, and exceeds them by no more than the normal build's own depth and an
    interrupt's frame (one may land while the loop is that deep)."""
    _, header = policy_export
    deep = make_firmware(tmp_path / "deep", f"POLICY={header}", f"EXTRA_DEFS=-DSF_TEST_STACK_BYTES={DEEP}")
    base, s = sram_of(harness, policy_elf), sram_of(harness, deep)
    print(f"stack: {base['stack_b']} B, with {DEEP} B more in the loop {s['stack_b']} B")
    assert DEEP + 4 <= s["stack_b"] <= DEEP + base["stack_b"] + ISR_FRAME
    assert s["static_b"] == base["static_b"]


def test_a_stack_overflow_stops_the_evaluation(harness, policy_export, tmp_path):
    """A build whose loop takes more stack than the SRAM has above its static data: the harness
    sees the never-written gap start past the ELF's _end, and the firmware agent raises,
    naming it, instead of reporting the corrupted run's figures."""
    _, header = policy_export
    elf = make_firmware(tmp_path / "overflow", f"POLICY={header}", "EXTRA_DEFS=-DSF_TEST_STACK_BYTES=1900")
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 0.6}}))
    agent = FirmwareAgent(env.cfg, elf=elf)
    with pytest.raises(FirmwareError, match="stack overflow: the stack reached the static data"):
        run_episode(agent, env, "cruise", 0)
    assert agent.run_summary["stack_overflow"] == 1


def test_the_agent_reports_the_deepest_stack_per_episode(harness, policy_elf, tmp_path):
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 1.2}}))
    agent = FirmwareAgent(env.cfg, elf=policy_elf)
    ep = run_episode(agent, env, "cruise", 0)
    assert agent.proc is None  # the episode's harness is closed for its summary
    assert ep.extra["stack_b"] == agent.run_summary["stack_b"] > 0
    assert {"infer_cycles", "step_cycles"} <= ep.extra.keys()
    # an evaluation's metrics.json carries the suite's figures
    write_results([ep], tmp_path / "eval", "firmware", env.cfg)
    fw = read_json(tmp_path / "eval" / "metrics.json")["firmware"]
    assert fw["stack_b"] == ep.extra["stack_b"] and fw["stack_episodes"] == 1


def test_suite_statistics_take_the_deepest_stack_and_the_median_cycles():
    eps = [{"stack_b": 100, "infer_cycles": 7000}, {"stack_b": 130, "infer_cycles": 7100},
           {"stack_b": 90, "infer_cycles": 7050}, {"stack_b": 95}]
    assert summarise_stats(eps) == {"infer_cycles": 7050, "stack_b": 130, "stack_episodes": 4}
    assert summarise_stats([{"infer_cycles": 7000}, {"stack_b": 90}])["stack_episodes"] == 1  # one unmeasured


def test_parse_summary_reads_the_sram_line():
    text = ("harness: sram never written 1774 B of 2048 at 0x01a9..0x0897; static data below 169 B, stack above 105 B\n"
            "harness: stopped (state 2) at cycle 20; resets 1; steps 6, asleep 3 for 9 cycles\n")
    s = parse_summary(text)
    assert (s["sram_free"], s["sram_b"], s["static_b"], s["stack_b"], s["cycle"]) == (1774, 2048, 169, 105, 20)
    assert "stack_overflow" not in s
    bad = text.replace("harness: stopped", "harness: STACK OVERFLOW: the static data ends at 0x01a9 (_end) but ...\n"
                                            "harness: stopped")
    assert parse_summary(bad)["stack_overflow"] == 1
