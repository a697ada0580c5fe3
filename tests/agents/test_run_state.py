"""What a run folder is (``sonarfollow.common.runstate``): the status training writes at its start, at
every checkpoint and at its end; ``killed?`` when the recorded process is gone; commands that
take a model refusing one of an unfinished run (unless ``--allow-unfinished``); a resume adding
up the training time of every part."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sonarfollow.common import runstate
from sonarfollow.training import train as tr
from sonarfollow.common.jsonio import read_json, write_json
from tests.agents.test_train import TINY
from tests.test_cli_errors import shown_lines, sonarfollow


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _fake_run(folder: Path, **meta) -> Path:
    """A run folder as train lays it out, with the given meta.json (the model: any bytes)."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text("train: {}\nenv: {}\n")
    (folder / "best_model.zip").write_bytes(b"not read")
    write_json(folder / "meta.json", {"commit": "x", "seed": 0, **meta})
    return folder


@pytest.fixture(scope="module")
def short_env_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("env") / "env.yaml"
    p.write_text("episode:\n  duration_s: 2.0\n")
    return str(p)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, short_env_path):
    """One tiny training, its status recorded at every write of its meta.json."""
    real = runstate.set_status
    calls = []

    def spy(run_dir, meta, status, **fields):
        out = real(run_dir, meta, status, **fields)
        calls.append((status, read_json(Path(run_dir) / "meta.json")))  # as written, not as held
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(runstate, "set_status", spy)
    try:
        run = tr.train(overrides={**TINY, "env_config": short_env_path}, runs_dir=tmp_path_factory.mktemp("runs"),
                       final_eval=False, workers=1)
    finally:
        mp.undo()
    return run, calls


# -- the status training writes ---------------------------------------------------------------------
@pytest.mark.slow
def test_training_writes_its_status_at_the_start_every_checkpoint_and_the_end(finished_run):
    run, calls = finished_run
    statuses = [s for s, _ in calls]
    assert statuses == ["running", "running", "running", "finished"]  # start, checkpoints at 512 and 1024, end
    start, *checkpoints, end = [m for _, m in calls]
    assert start["pid"] == os.getpid() and start["host"] == socket.gethostname() and "checkpoint_step" not in start
    assert [c["checkpoint_step"] for c in checkpoints] == [c["steps"] for c in checkpoints] == [512, 1024]
    assert 0 < checkpoints[0]["train_seconds"] <= checkpoints[1]["train_seconds"] <= end["train_seconds"]
    assert end["steps"] >= 1024 and end["best_step"] is not None and "error" not in end
    state = read_json(run / "checkpoints" / "state.json")
    assert state["train_seconds"] == checkpoints[-1]["train_seconds"]  # what a resume starts from
    assert runstate.read_state(run).finished
    assert runstate.require_finished(run / "best_model.zip").status == "finished"


def test_a_failed_run_says_so_with_its_error(tmp_path, short_env_path, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("finalists could not be run\nsecond line")

    monkeypatch.setattr(tr, "choose_finalist", broken)
    with pytest.raises(RuntimeError):
        tr.train(overrides={**TINY, "env_config": short_env_path, "total_timesteps": 512}, runs_dir=tmp_path,
                 final_eval=False, workers=1)
    (run,) = tmp_path.iterdir()
    meta = read_json(run / "meta.json")
    assert meta["status"] == "failed" and meta["error"] == "RuntimeError: finalists could not be run"
    state = runstate.read_state(run)
    assert state.status == "failed" and state.checkpoint_step == 512
    assert state.describe() == "failed, RuntimeError: finalists could not be run; last checkpoint at step 512"
    with pytest.raises(runstate.RunStateError, match="--allow-unfinished"):
        runstate.require_finished(run)


# -- what readers make of it ------------------------------------------------------------------------
def test_a_running_status_whose_process_is_gone_reads_killed(tmp_path):
    run = _fake_run(tmp_path / "r", status="running", pid=_dead_pid(), pid_start="1", host=socket.gethostname(),
                    checkpoint_step=4096)
    state = runstate.read_state(run)
    assert state.status == "killed?" and state.alive is False and not state.finished
    assert "gone" in state.describe() and "last checkpoint at step 4,096" in state.describe()
    # a pid now naming another process (its start time differs) is no proof of life
    reused = _fake_run(tmp_path / "reused", status="running", pid=os.getpid(), pid_start="1",
                       host=socket.gethostname())
    assert runstate.read_state(reused).status == "killed?"
    alive = _fake_run(tmp_path / "alive", status="running", **runstate.process_fields())
    assert runstate.read_state(alive).status == "running" and runstate.read_state(alive).alive
    elsewhere = _fake_run(tmp_path / "elsewhere", status="running", pid=1, host="another-host")
    assert runstate.read_state(elsewhere).status == "running" and runstate.read_state(elsewhere).alive is None


def test_legacy_run_folders_count_as_finished_when_their_training_ended(tmp_path):
    """Written before statuses: what only the end of training wrote (``steps``, ``final``) tells."""
    ended = _fake_run(tmp_path / "ended", started="20250101-000000", train_seconds=12.0, steps=1024, curve=[])
    reported = _fake_run(tmp_path / "reported", final={"ppo": {}, "s-path": {}})
    never = _fake_run(tmp_path / "never", started="20250101-000000", train_seconds=0.0)
    assert runstate.read_state(ended).finished and runstate.read_state(ended).legacy
    assert runstate.read_state(reported).finished
    assert runstate.read_state(never).status == "unknown"
    assert runstate.require_finished(ended / "best_model.zip").finished
    with pytest.raises(runstate.RunStateError, match="never ended"):
        runstate.require_finished(never)


def test_require_finished_names_the_folder_and_its_status(tmp_path, capsys):
    run = _fake_run(tmp_path / "r", status="interrupted", pid=1, host="h")
    for path in (run, run / "best_model.zip", run / "checkpoints" / "latest.zip", run / "candidates" / "step_0.zip"):
        with pytest.raises(runstate.RunStateError) as exc:
            runstate.require_finished(path)
        assert str(exc.value) == (f"{run} is not finished (status: interrupted; never reached a checkpoint): "
                                  "pass --allow-unfinished to use it anyway")
    assert runstate.require_finished(run, allow_unfinished=True).status == "interrupted"
    assert "warning:" in capsys.readouterr().err
    # outside any run folder (the shipped policy's: no meta.json), or missing: not this check's business
    (tmp_path / "loose").mkdir()
    (tmp_path / "loose" / "policy.zip").write_bytes(b"")
    (tmp_path / "loose" / "config.yaml").write_text("")
    assert runstate.require_finished(tmp_path / "loose" / "policy.zip") is None
    assert runstate.require_finished(tmp_path / "nowhere.zip") is None


def test_the_shipped_policy_is_in_no_run_folder():
    from sonarfollow.export.actor import DEFAULT_MODEL

    assert runstate.find_run_dir(DEFAULT_MODEL) is None
    assert runstate.require_finished(DEFAULT_MODEL) is None


def test_an_unreadable_meta_is_unknown_not_a_crash(tmp_path):
    run = _fake_run(tmp_path / "r")
    (run / "meta.json").write_text('{"status": "runn')
    state = runstate.read_state(run)
    assert state.status == "unknown" and "unreadable" in state.detail
    write_json(run / "meta.json", {"status": "paused"})
    assert runstate.read_state(run).status == "unknown"


# -- ship -------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_ship_refuses_an_unfinished_run_unless_allowed(tmp_path, finished_run, monkeypatch):
    from sonarfollow.export import ship as shipping

    run = tmp_path / "run"
    shutil.copytree(finished_run[0], run)
    monkeypatch.setattr(shipping, "DEFAULT_MODEL", tmp_path / "shipped" / "policy.zip")
    monkeypatch.setattr(shipping, "GENERATED_DIR", tmp_path / "generated")
    monkeypatch.setattr(shipping, "SHIPPED_REPORT", tmp_path / "shipped" / "report")  # not the docs' own
    meta = read_json(run / "meta.json")
    write_json(run / "meta.json", {**meta, "status": "running", "pid": _dead_pid(), "host": socket.gethostname()})
    with pytest.raises(runstate.RunStateError, match=r"is not finished \(status: killed\?.*--allow-unfinished"):
        shipping.ship(run)
    assert not (tmp_path / "shipped").exists() and not (tmp_path / "generated").exists()  # nothing replaced
    # the command says the same, in one line (a fake run: were it not refused, its model could not
    # be exported and nothing of the real shipped policy would be replaced either)
    fake = _fake_run(tmp_path / "fake", status="running", pid=_dead_pid(), pid_start="1", host=socket.gethostname())
    res = sonarfollow("ship", str(fake), cwd=tmp_path)
    assert res.returncode == 2 and len(shown_lines(res.stderr)) == 1, res.stderr
    assert shown_lines(res.stderr)[0].startswith(f"sonarfollow ship: error: {fake} is not finished (status: killed?")
    assert "--allow-unfinished" in shown_lines(res.stderr)[0]
    model, _ = shipping.ship(run, allow_unfinished=True)
    assert model.read_bytes() == (run / "best_model.zip").read_bytes()
    # a run folder of before statuses, whose training ended, ships as it did
    legacy = {k: v for k, v in meta.items() if k not in ("status", "pid", "pid_start", "host", "updated")}
    write_json(run / "meta.json", legacy)
    shipping.ship(run)


# -- resume -----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_resume_adds_up_the_training_time_of_every_part(tmp_path, short_env_path, monkeypatch):
    """The killed part's time up to its last checkpoint counts (what that checkpoint's state
    recorded); its time after it does not: the steps it made then are made again."""
    real_save = tr._atomic_save
    n = []

    def die_at_the_second_checkpoint(model, path):
        if path.name == "latest.zip":
            n.append(path)
            if len(n) == 2:
                raise KeyboardInterrupt
        real_save(model, path)

    monkeypatch.setattr(tr, "_atomic_save", die_at_the_second_checkpoint)
    over = {**TINY, "env_config": short_env_path, "total_timesteps": 1536, "checkpoint_interval_steps": 768}
    with pytest.raises(KeyboardInterrupt):
        tr.train(overrides=over, runs_dir=tmp_path / "runs", final_eval=False, workers=1)
    monkeypatch.setattr(tr, "_atomic_save", real_save)
    (run,) = (tmp_path / "runs").iterdir()
    meta, state = read_json(run / "meta.json"), read_json(run / "checkpoints" / "state.json")
    assert meta["status"] == "interrupted" and meta["checkpoint_step"] == state["num_timesteps"] == 768
    assert meta["train_seconds"] == state["train_seconds"] > 0
    assert runstate.read_state(run).describe() == "interrupted; last checkpoint at step 768"
    # the first part took 1000 s up to its checkpoint (meta.json's figure is not the one read)
    write_json(run / "checkpoints" / "state.json", {**state, "train_seconds": 1000.0})
    write_json(run / "meta.json", {**meta, "train_seconds": 5.0})
    t0 = time.time()
    tr.train(resume=run, final_eval=False, workers=1)
    meta = read_json(run / "meta.json")
    assert meta["status"] == "finished" and meta["resumes"] == 1 and meta["steps"] >= 1536
    assert 1000.0 < meta["train_seconds"] < 1000.0 + (time.time() - t0)


def test_resume_refuses_a_run_under_way(tmp_path):
    run = _fake_run(tmp_path / "r", status="running", **runstate.process_fields())
    (run / "config.yaml").write_text(yaml.safe_dump({"train": tr.dump_train_config(tr.load_train_config()),
                                                     "env": tr.dump_env_config(tr.load_configs()[1])}))
    with pytest.raises(runstate.RunStateError, match="is being trained"):
        tr.train(resume=run)


@pytest.mark.slow
def test_a_real_kill_before_the_first_checkpoint(tmp_path, short_env_path):
    """``kill -9`` of a training before its first checkpoint: the folder has a best_model.zip
    (the step-0 model) and says ``running``; readers see ``killed?``, evaluate refuses it (and
    takes it with --allow-unfinished), and a resume says there is nothing to resume from."""
    conf = tmp_path / "long.yaml"
    conf.write_text(yaml.safe_dump({
        "total_timesteps": 1_000_000, "n_envs": 1, "env_config": short_env_path, "nominal_ramp_steps": 0,
        "checkpoint_interval_steps": 900_000, "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1},
        "behaviour_cloning": {"enabled": False},
        "eval": {"interval_steps": 900_000, "seeds": 1, "final_seeds": 1, "finalists": 1}}))
    runs = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "sonarfollow.cli", "train", "--config", str(conf),
                             "--runs-dir", str(runs)], cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 240
        run = None
        while time.time() < deadline and proc.poll() is None:
            found = list(runs.glob("*/best_model.zip")) if runs.is_dir() else []
            if found:
                run = found[0].parent
                break
            time.sleep(0.2)
        assert run is not None, "the training wrote no best_model.zip"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "checkpoints" / "latest.zip").exists()
    meta = read_json(run / "meta.json")
    assert meta["status"] == "running" and meta["pid"] == proc.pid
    assert runstate.read_state(run).status == "killed?"

    ev = ["evaluate", "--agent", str(run), "--seeds", "1", "--workers", "1", "--env-config", short_env_path]
    res = sonarfollow(*ev, "--out", str(tmp_path / "ev"), cwd=tmp_path)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0] == (f"sonarfollow evaluate: error: {run} is not finished (status: killed?, pid {proc.pid} gone; "
                        "never reached a checkpoint): pass --allow-unfinished to use it anyway")
    assert not (tmp_path / "ev").exists()
    res = sonarfollow(*ev, "--out", str(tmp_path / "ev"), "--allow-unfinished", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "ev" / "metrics.json").is_file()

    res = sonarfollow("train", "--resume", str(run), cwd=tmp_path)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0] == (f"sonarfollow train: error: {run} never reached a checkpoint (status: killed?, pid {proc.pid} "
                        "gone): nothing to resume from; train it afresh")
    assert json.loads((run / "meta.json").read_text())["status"] == "running"  # the refusal changed nothing
