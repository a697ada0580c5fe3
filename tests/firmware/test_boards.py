"""Board profiles in simavr: the same world episode gives the same commands on every board (so
the same metrics), the bridge's pins as Seeed's library drives them, and the bring-up build's
wiring checks."""

import re
import subprocess

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.agents.firmware_agent import FirmwareAgent, FirmwareError, board_of_elf, ensure_harness
from sonarfollow.contract import BOARDS, DEFAULT_BOARD
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from tests.firmware.conftest import make_firmware


def test_every_board_follows_the_same_episode_alike(board_policy_elf):
    """Not bit-identical: an echo is timed with micros() (4 us ticks), and each board's motor
    code takes its own cycles before the trigger, so an edge can fall into the next tick -- the
    real robot's jitter too. Each board's commands equal the int8 reference (the in-the-loop
    tests); here the readings agree to a tick and the episode's metrics agree."""
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 6.0}}))
    runs = {}
    for board in sorted(BOARDS):
        agent = FirmwareAgent(env.cfg, elf=board_policy_elf(board))
        ep = run_episode(agent, env, "s_curve", 7)
        agent.close()
        gap = np.array(ep.trace["gap"])
        runs[board] = (agent.telemetry, float(np.sqrt(np.mean((gap - env.cfg.reward.safety_distance_m) ** 2))),
                       ep.collision, float(np.mean(ep.trace["visible"])))
        assert sum(t.pwm != (0, 0) for t in agent.telemetry) > 50, f"{board}: the policy hardly drove"
    tel0, rms0, coll0, vis0 = runs[DEFAULT_BOARD]
    for board, (tel, rms, coll, vis) in runs.items():
        assert len(tel) == len(tel0)
        for a, b in zip(tel[:5], tel0[:5]):  # before the commands part: the same world, a tick apart at most
            assert max(abs(x - y) for x, y in zip(a.ticks, b.ticks)) <= 1 and a.status == b.status
        assert abs(rms - rms0) < 0.005 and coll == coll0 and abs(vis - vis0) < 0.02, (board, rms, rms0)


def test_an_elf_says_its_board(board_policy_elf, tmp_path):
    for board in BOARDS:
        assert board_of_elf(board_policy_elf(board)) == board
    junk = tmp_path / "x.elf"
    junk.write_bytes(b"\x7fELF B sonarfollow board=mega ctrl=\x00")
    with pytest.raises(FirmwareError, match="cannot tell its board"):
        board_of_elf(junk)
    junk.write_bytes(b"\x7fELF B sonarfollow ctrl=\x00")  # built before board profiles: an Uno build
    assert board_of_elf(junk) == "uno"


def _harness_lines(board: str, elf, echoes: str, periods: int, seconds: float) -> list[str]:
    """Run the board's harness with the same echo answer every period; its stdout lines."""
    harness = ensure_harness(board)
    res = subprocess.run([str(harness), str(elf), str(seconds)], input=echoes * periods, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return [ln for ln in res.stdout.splitlines() if ln[:2] in ("B ", "T ", "W ", "M ")]  # not simavr's own


@pytest.fixture(scope="module")
def bringup_elfs(tmp_path_factory):
    return {b: make_firmware(tmp_path_factory.mktemp(f"bringup-{b}"), "BRINGUP=1", f"BOARD={b}") for b in BOARDS}


@pytest.mark.parametrize("board", sorted(BOARDS))
def test_bringup_drives_each_wheel_each_way_then_checks_the_sonars(board, bringup_elfs):
    # left module echoes 1162 us (20 cm, half a tick from a tick edge), the right one is silent (a broken wire)
    lines = _harness_lines(board, bringup_elfs[board], "E 1162 -1\n", 4 * 17 + 50 + 2, 8.0)
    assert lines[0].startswith("B sonarfollow") and f"board={board}" in lines[0] and "bringup=1" in lines[0]
    motors = [tuple(int(v) for v in ln.split()[2:]) for ln in lines if ln.startswith("M ")]
    steps = [ln for ln in lines if ln.startswith("W step=")]
    assert [s.split()[1:5] for s in steps[:4]] == [
        ["step=0", "motor", "left", "forward"], ["step=1", "motor", "left", "reverse"],
        ["step=2", "motor", "right", "forward"], ["step=3", "motor", "right", "reverse"]]
    # the pins the harness reads back: each side alone, each way, for ~1 s (17 periods)
    for k, want in enumerate([(100, 0), (-100, 0), (0, 100), (0, -100)]):
        assert motors[1 + 17 * k: 17 * (k + 1)] == [want] * 16, f"step {k}"
    assert all(m == (0, 0) for m in motors[1 + 4 * 17: 4 * 17 + 50])  # sonar step: motors off
    sonar = [ln for ln in lines if ln.startswith("W sonar ")]
    # echo edges are timed with micros(): a tick or two of ISR latency (8 us, 1 mm)
    assert len(sonar) == 50 and all(re.fullmatch(r"W sonar left=(199|200|201)mm right=SILENT", ln) for ln in sonar)
    verdict = [ln for ln in lines if ln.startswith("W verdict")]
    m = re.match(r"W verdict sonar left ok=50 no_echo=0 silent=0 min_ticks=(\d+) max_ticks=(\d+) ok$", verdict[0])
    assert m and 288 <= int(m.group(1)) <= int(m.group(2)) <= 292, verdict[0]
    assert verdict[1].startswith("W verdict sonar right ok=0 no_echo=0 silent=50") and "FAIL(silent" in verdict[1]


SHORTED = r"""
#include <avr/io.h>
#include <util/delay.h>
int main(void)
{
    DDRD = (1 << 4) | (1 << 5) | (1 << 6);
    PORTD = (1 << 4) | (1 << 5) | (1 << 6); /* enable, left forward AND left reverse */
    DDRC = 1;
    PORTC = 1; /* the left trigger pulse: the harness reads the pins at its falling edge */
    _delay_us(10);
    PORTC = 0;
    for (;;) {
    }
}
"""


def test_hercules_harness_stops_on_both_bridge_pins_of_a_side_high(tmp_path):
    src, elf = tmp_path / "short.c", tmp_path / "short.elf"
    src.write_text(SHORTED)
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", "-o", str(elf), str(src)], check=True)
    res = subprocess.run([str(ensure_harness("hercules")), str(elf), "1"], input="", capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 4 and "left forward and reverse pins both high" in res.stderr
