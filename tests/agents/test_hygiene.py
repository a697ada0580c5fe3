"""Nothing orphaned, nothing half-written: workers die with a ``kill -9``-ed parent, Ctrl-C ends
in one line with the command that continues, resume cleans what an interrupted save left."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sonarfollow.training import train as tr
from sonarfollow.envs.config import ConfigError

TINY_YAML = """\
total_timesteps: 100000000      # runs until the test stops it
n_envs: 2
vec_env: subproc               # worker processes: what these tests are about
env_config: {env}
ppo: {{n_steps: 64, batch_size: 64, n_epochs: 1}}
behaviour_cloning: {{enabled: false}}
eval: {{interval_steps: 100000000, seeds: 1}}
checkpoint_interval_steps: 128
"""


@pytest.fixture
def tiny_config(tmp_path):
    env = tmp_path / "env.yaml"
    env.write_text("episode:\n  duration_s: 1.0\n")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY_YAML.format(env=env))  # a partial training config: the rest is the default
    return cfg


def children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []


def alive(pid: int) -> bool:
    """Running (a zombie waiting for a reaper counts as dead)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return "\nState:\tZ" not in status


def wait_for(cond, timeout: float, what: str):
    t0 = time.time()
    while time.time() - t0 < timeout:
        got = cond()
        if got:
            return got
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def start(*args, cwd: Path) -> subprocess.Popen:
    """The CLI with stderr to a file (an orphan holding a pipe would block the test)."""
    err = open(cwd / f"stderr.{time.monotonic_ns()}", "w+")
    proc = subprocess.Popen([sys.executable, "-m", "sonarfollow.cli", *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=err, text=True)
    proc.err_file = err
    return proc


def finish(proc: subprocess.Popen, timeout: float = 60) -> str:
    """Wait for the process; its stderr."""
    try:
        proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    proc.err_file.seek(0)
    return proc.err_file.read()


def kill_leftovers(pids) -> None:
    for pid in pids:  # only when the test failed: our own children, by pid
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def message_lines(stderr: str) -> list[str]:
    lines = [ln.rsplit("\r", 1)[-1].strip() for ln in stderr.split("\n")]
    return [ln for ln in lines if ln and "step/s" not in ln and "it/s" not in ln and "s/step" not in ln]


pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")


@pytest.mark.slow
@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_workers_die_with_a_killed_parent(tiny_config, tmp_path, command):
    args = (["train", "--config", str(tiny_config), "--runs-dir", str(tmp_path / "runs")] if command == "train" else
            ["evaluate", "--agent", "s-path", "--seeds", "50", "--workers", "2", "--out", str(tmp_path / "res")])
    proc = start(*args, cwd=tmp_path)
    kids = []
    try:
        wait_for(lambda: len(children(proc.pid)) >= 2, 120, "two worker processes")
        time.sleep(1.0)  # the workers past their start-up
        kids = children(proc.pid)
        assert all(alive(k) for k in kids)
        proc.send_signal(signal.SIGKILL)
        finish(proc, 10)
        wait_for(lambda: not any(alive(k) for k in kids), 10, f"workers {kids} to die with their parent")
    finally:
        finish(proc, 10)
        kill_leftovers(kids)


@pytest.mark.slow
def test_ctrl_c_in_train_is_one_line_with_the_resume_command_and_resume_cleans_up(tiny_config, tmp_path):
    proc = start("train", "--config", str(tiny_config), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    kids = []
    try:
        latest = wait_for(lambda: next((tmp_path / "runs").glob("*/checkpoints/state.json"), None), 120,
                          "a first checkpoint")
        kids = children(proc.pid)
        proc.send_signal(signal.SIGINT)
        err = finish(proc)
    finally:
        finish(proc)
        kill_leftovers(kids)
    run = latest.parent.parent
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert message_lines(err) == [f"sonarfollow train: interrupted; continue with: sonarfollow train --resume {run}"]
    assert not any(alive(k) for k in kids)

    # what a kill in the middle of a save leaves: resume removes it, then runs on
    planted = [run / "checkpoints" / "latest.tmp.zip", run / "checkpoints" / "state.tmp", run / "best_model.tmp.zip"]
    for p in planted:
        p.write_bytes(b"half")
    proc = start("train", "--resume", str(run), cwd=tmp_path)
    try:
        wait_for(lambda: not any(p.exists() for p in planted), 120, "the resume to clean up")
        state = run / "checkpoints" / "state.json"
        before = json.loads(state.read_text())["num_timesteps"]
        # training again (a SIGINT inside fork()'s handlers is swallowed by Python itself)
        wait_for(lambda: json.loads(state.read_text())["num_timesteps"] > before, 120, "a checkpoint of the resumed run")
        kids = children(proc.pid)
        proc.send_signal(signal.SIGINT)
        err = finish(proc)
    finally:
        finish(proc)
        kill_leftovers(kids)
    assert proc.returncode == 130 and "Traceback" not in err, err
    lines = message_lines(err)
    assert lines[-1] == f"sonarfollow train: interrupted; continue with: sonarfollow train --resume {run}"
    assert all(ln.startswith("removed ") for ln in lines[:-1]) and len(lines) == 1 + len(planted)


def test_run_folders_never_collide(tmp_path):
    a = tr.new_run_dir(tmp_path, "SonarFollow-v0__ppo__0__20260101-000000")
    b = tr.new_run_dir(tmp_path, "SonarFollow-v0__ppo__0__20260101-000000")
    c = tr.new_run_dir(tmp_path, "SonarFollow-v0__ppo__0__20260101-000000")
    assert [a.name, b.name, c.name] == ["SonarFollow-v0__ppo__0__20260101-000000",
                                        "SonarFollow-v0__ppo__0__20260101-000000__2",
                                        "SonarFollow-v0__ppo__0__20260101-000000__3"]


def test_partial_training_config_is_merged_over_the_default(tmp_path):
    p = tmp_path / "two_keys.yaml"
    p.write_text("seed: 7\nppo: {gamma: 0.9}\n")
    cfg, default = tr.load_train_config(p), tr.load_train_config()
    assert cfg.seed == 7 and cfg.ppo.gamma == 0.9
    assert cfg.ppo.n_steps == default.ppo.n_steps and cfg.policy == default.policy


def test_broken_state_json_is_named(tmp_path):
    bad = tmp_path / "state.json"
    bad.write_text('{"num_timesteps": 1,\n')
    with pytest.raises(ConfigError, match=f"{bad} is unreadable"):
        tr._read_json(bad)
