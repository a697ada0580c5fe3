"""End to end without hardware: the firmware in simavr with its UART on a pseudo-terminal,
``sonarfollow monitor`` reading it like a serial port, ``sonarfollow replay`` proving from the
log that every command is the exported policy's."""

import csv
import os
import signal
import subprocess
import sys

import pytest

from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.agents.firmware_agent import FirmwareAgent
from sonarfollow.telemetry.monitor import COLUMNS, SHIPPED_EXPORT, read_log, replay
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.cgen import load_header_model, model_crc32

CLI = [sys.executable, "-m", "sonarfollow.cli"]


def _start_monitor(port: str, log, *extra: str) -> subprocess.Popen:
    mon = subprocess.Popen([*CLI, "monitor", "--port", port, "--log", str(log), *extra], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    first = mon.stdout.readline()  # the port is open (and its input flushed) once this is printed
    assert first.startswith("monitor: "), first + mon.stderr.read()
    return mon


@pytest.fixture(scope="module")
def monitored_run(tmp_path_factory, policy_export, board_policy_elf):
    """A Hercules build of the test policy driving a 5-s episode, its UART on a pty that the
    monitor reads; the log, the agent's own telemetry and the monitor's output."""
    d = tmp_path_factory.mktemp("monitor")
    master, slave = os.openpty()
    try:
        mon = _start_monitor(os.ttyname(slave), d / "log.csv")
        env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 5.0}}))
        agent = FirmwareAgent(env.cfg, elf=board_policy_elf("hercules"), uart_fd=master)
        run_episode(agent, env, "s_curve", 2)
        agent.close()
    finally:
        os.close(master)  # the serial line hangs up: the monitor ends
        out, err = mon.communicate(timeout=30)
        os.close(slave)
    assert mon.returncode == 0, err
    return d / "log.csv", agent, out


def test_monitor_logs_every_line_the_firmware_sent(monitored_run):
    log, agent, out = monitored_run
    assert "port closed" in out and "seq " in out  # the live view, then why it ended
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == COLUMNS
    assert [r["text"] for r in rows if r["kind"] == "B"] == agent.boots
    logged = [tuple(int(r[k]) for k in COLUMNS[2:12]) for r in rows if r["kind"] == "T"]
    sent = [(t.seq, *t.ticks, *t.status, *t.pwm, t.mode, t.infer_cycles, t.step_cycles) for t in agent.telemetry]
    assert len(sent) >= 80 and logged == sent
    assert not [r for r in rows if r["kind"] == "?"]


def test_replay_proves_the_robot_ran_the_exported_policy(monitored_run, policy_export, tmp_path):
    log, _, _ = monitored_run
    q, header = policy_export
    res = subprocess.run([*CLI, "replay", str(log), "--export", str(header), "--plot", str(tmp_path / "p.png")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    checked = int(res.stdout.split(" of ")[1].split()[0])
    assert checked >= 70 and f"{checked} of {checked} driving commands equal" in res.stdout
    assert "EQUAL" in res.stdout and (tmp_path / "p.png").stat().st_size > 10_000
    # against another export, the boot line's CRC names the wrong model: not proven
    other = subprocess.run([*CLI, "replay", str(log), "--export", str(SHIPPED_EXPORT), "--plot",
                            str(tmp_path / "o.png")], capture_output=True, text=True, timeout=60)
    assert other.returncode == 1 and f"model={model_crc32(q):08x}" in other.stdout and "NOT PROVEN" in other.stdout


def _write_log(rows: list[dict], path):
    """A monitor log with these rows (edited copies of a real one)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return path


def test_one_changed_command_in_the_log_is_caught(monitored_run, policy_export, tmp_path):
    log, _, _ = monitored_run
    q, header = policy_export
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    k = next(i for i, r in enumerate(rows) if r["kind"] == "T" and r["mode"] == "0" and int(r["seq"]) > 30)
    rows[k]["pwm_l"] = str(int(rows[k]["pwm_l"]) + 1)
    bad = _write_log(rows, tmp_path / "bad.csv")
    res = replay(read_log(bad), load_header_model(header))
    assert not res.ok and len(res.mismatches) == 1 and f"seq {rows[k]['seq']}" in res.mismatches[0]
    assert res.equal == res.checked - 1


def test_a_gap_in_the_log_is_not_counted_as_proof(monitored_run, policy_export, tmp_path):
    log, _, _ = monitored_run
    q, header = policy_export
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    t = [i for i, r in enumerate(rows) if r["kind"] == "T"]
    del rows[t[40]:t[42]]  # two lines lost on the wire
    cut = _write_log(rows, tmp_path / "cut.csv")
    res = replay(read_log(cut), load_header_model(header))
    from sonarfollow.telemetry.monitor import _resync_periods

    after = sum(1 for r in rows[t[40]:] if r["kind"] == "T" and r["mode"] == "0")  # driving periods after the gap
    assert res.ok and res.unverifiable == min(_resync_periods(q.inputs), after) and any("gap" in p for p in res.problems)


def test_monitor_stops_cleanly_on_ctrl_c(tmp_path):
    master, slave = os.openpty()
    try:
        mon = _start_monitor(os.ttyname(slave), tmp_path / "log.csv")
        os.write(master, b"B sonarfollow board=uno ctrl=policy model=0badc0de selftest=ok reset=power-on\n"
                         b"T 0 1000 1010 0 0 12 -3 0 13954 14221\nT 1 10")  # the last line cut by Ctrl-C
        import time

        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (tmp_path / "log.csv").read_text().count("\n") < 3:
            time.sleep(0.05)
        mon.send_signal(signal.SIGINT)
        out, err = mon.communicate(timeout=10)
    finally:
        os.close(master)
        os.close(slave)
    assert mon.returncode == 0, err
    assert "interrupted (Ctrl-C); 1 telemetry lines, 1 boot lines" in out
    segs = read_log(tmp_path / "log.csv")
    assert segs[0].boot["model"] == "0badc0de" and segs[0].rows[0].pwm == (12, -3)


def test_a_missing_port_and_a_foreign_log_are_named(tmp_path):
    res = subprocess.run([*CLI, "monitor", "--port", str(tmp_path / "ttyNONE"), "--log", str(tmp_path / "l.csv")],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "cannot open serial port" in res.stderr
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    res = subprocess.run([*CLI, "replay", str(tmp_path / "x.csv")], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "not a monitor log" in res.stderr
