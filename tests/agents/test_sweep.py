"""``sonarfollow sweep``: sweep files refused with the key named, the SQLite default (results,
resume, pruning, the best config reproducing its score), and two worker processes sharing a
study on a real PostgreSQL server, one of them killed mid-trial. Nothing mocked; tiny trials."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml

from sonarfollow import cli
from sonarfollow.training import sweep as sw
from sonarfollow.training.train import train
from sonarfollow.envs.config import ConfigError, load_env_config

TINY_TRIAL = {  # ~1-2 s of training per trial
    "n_envs": 1,
    "ppo": {"n_steps": 256, "batch_size": 128, "n_epochs": 2},
    "behaviour_cloning": {"enabled": True, "episodes": 2, "epochs": 3, "dagger_iterations": 0,
                          "critic_warmup_steps": 0},
    "eval": {"interval_steps": 256, "seeds": 1, "final_seeds": 1, "finalist_seeds": 1},
    "checkpoint_interval_steps": 512,
}
pytestmark = pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
SPACE = {"ppo.learning_rate": {"low": 1.0e-4, "high": 1.0e-2, "log": True},
         "behaviour_cloning.learning_rate": {"low": 1.0e-4, "high": 1.0e-2, "log": True},
         "env.reward.search": {"choices": [0.1, 0.5]}}


def write_sweep(tmp: Path, name: str = "tiny", **changes) -> Path:
    env = tmp / "short.yaml"
    env.write_text("episode: {duration_s: 3.0}\n")
    data = {"trials": 3, "seed": 0, "budget_steps": 1024, "env_config": str(env), "overrides": TINY_TRIAL,
            "sampler": {"kind": "random"}, "pruner": {"kind": "none"},
            "workers": {"heartbeat_s": 1, "grace_s": 3}, "final_report": False, "space": SPACE}
    data.update(changes)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("changes, match", [
    ({"space": {"ppo.learnin_rate": {"low": 1e-5, "high": 1e-3}}},
     r"space\.ppo\.learnin_rate: unknown key 'learnin_rate' \(did you mean 'learning_rate'\?\)"),
    ({"space": {"env.reward.serch": {"choices": [0.1]}}}, r"space\.env\.reward\.serch: unknown key 'serch'"),
    ({"space": {"ppo": {"low": 1, "high": 2}}}, r"space\.ppo: names a section"),
    ({"space": {"ppo.learning_rate": {"low": -1.0, "high": 1e-3}}},
     r"space\.ppo\.learning_rate: the value -1\.0 is refused(.|\n)*ppo\.learning_rate: Input should be greater than 0"),
    ({"space": {"env.reward.search": {"choices": [0.1, -2.0]}}}, r"space\.env\.reward\.search: the value -2\.0"),
    ({"space": {"seed": {"low": 0.0, "high": 5.0}}}, r"space\.seed: the key takes integers"),
    ({"space": {"ppo.learning_rate": {"low": 0.0, "high": 1e-3, "log": True}}},
     r"space\.ppo\.learning_rate: Value error, a log range needs low > 0"),
    ({"space": {"total_timesteps": {"low": 1, "high": 9}}},
     r"space\.total_timesteps: set by the sweep file's budget_steps"),
    ({"space": {}}, r"space: List should have at least 1 item|space: Dictionary should have at least 1 item"),
    ({"trails": 3}, r"trails: unknown key"),
    ({"objective": {"metric": "rms"}}, r"objective\.metric"),
    ({"overrides": {"ppo": {"gama": 0.9}}}, r"ppo\.gama: unknown key"),
    ({"pruner": {"kind": "threshold"}}, r"pruner: Value error, lower is required"),
    ({"overrides": {**TINY_TRIAL, "ppo": {"learning_rate": 1e-4}}}, r"space\.ppo\.learning_rate: also fixed"),
])
def test_bad_sweep_file_is_refused_before_any_trial(tmp_path, changes, match):
    path = write_sweep(tmp_path, **changes)
    with pytest.raises(ConfigError, match=match):
        sw.run_sweep(path, runs_dir=tmp_path / "runs")
    assert not (tmp_path / "runs").exists()  # no study, no folder


def test_cli_names_the_bad_key(tmp_path, capsys):
    path = write_sweep(tmp_path, space={"ppo.learnin_rate": {"low": 1e-5, "high": 1e-3}})
    assert cli.main(["sweep", "--config", str(path), "--runs-dir", str(tmp_path / "runs")]) == 2
    assert "space.ppo.learnin_rate: unknown key" in capsys.readouterr().err


def test_objective_carries_model_selections_penalties():
    from sonarfollow.evaluation.score import score

    clean = {"in_beam_rms_m": 0.05, "track_err_median_m": 0.07, "in_band": 0.6, "collision_rate": 0.0, "lost_rate": 0.4, "dduty": 0.05, "energy_j": 40.0}
    crash = {**clean, "collision_rate": 0.2, "lost_rate": 0.5}
    assert sw.objective_value(crash, "score") == score(crash) == pytest.approx(0.6 - 0.05 - 0.5 - 2 * 0.2)
    assert sw.objective_value(clean, "in_band") == pytest.approx(0.6 - 0.4)
    assert sw.objective_value(clean, "in_beam_rms_m") == pytest.approx(-0.05 - 0.4)
    assert sw.objective_value(clean, "track_err_median_m") == pytest.approx(-0.07 - 0.4)
    never_seen = {**clean, "in_beam_rms_m": float("nan"), "lost_rate": 1.0}  # no step in the beam
    assert sw.objective_value(never_seen, "in_beam_rms_m") == pytest.approx(-5.0 - 1.0)
    # a crash costs the same under every metric: 2 per collision rate, 1 per lost rate
    for metric in ("track_err_median_m", "in_beam_rms_m", "in_band", "dduty", "energy_j"):
        cost = sw.objective_value(clean, metric) - sw.objective_value(crash, metric)
        assert cost == pytest.approx(2.0 * 0.2 + 0.1), metric


def _run_folders(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("SonarFollow-v0__"))


@pytest.mark.slow
def test_sqlite_default_results_resume_and_the_best_config_reproduces(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write_sweep(tmp_path, name="lite", final_report=True)
    folder = sw.run_sweep(path)  # the default storage: runs/sweeps.db
    assert (tmp_path / "runs" / "sweeps.db").is_file() and folder == Path("runs") / "sweep__lite"
    study = optuna.load_study(study_name="lite", storage="sqlite:///runs/sweeps.db")
    trials = study.get_trials()
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE] * 3
    assert len({t.value for t in trials}) > 1  # the values searched make a difference (else reproducing means nothing)
    names = _run_folders(folder)
    assert [n.split("__")[1] for n in names] == ["lite-t0000", "lite-t0001", "lite-t0002"]
    for t in trials:
        run = Path(t.user_attrs["run_dir"])
        assert (run / "final_model.zip").is_file() and (run / "best_model.zip").is_file()
        assert "## Full suite (1 seeds x 9 scenarios)" in (run / "report.md").read_text()  # held-out report
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["train"]["ppo"]["learning_rate"] == t.params["ppo.learning_rate"]
        assert cfg["env"]["reward"]["search"] == t.params["env.reward.search"]
        assert cfg["train"]["total_timesteps"] == 1024
    md = (folder / "results.md").read_text()
    assert "3 complete, 0 pruned, 0 failed of 3 wanted" in md
    assert all(f"| {t.number} | complete | {t.value:.4g} |" in md for t in trials)
    assert len((folder / "results.csv").read_text().splitlines()) == 4
    for png in ("optimization_history.png", "param_importances.png"):
        assert (folder / png).read_bytes()[:4] == b"\x89PNG", png

    path = write_sweep(tmp_path, name="lite")  # no reports from now on: not a different sweep
    sw.run_sweep(path)  # rerun: the study is complete, nothing more runs
    assert len(study.get_trials()) == 3 and len(_run_folders(folder)) == 3
    with pytest.raises(ConfigError, match="made from a different sweep"):
        sw.run_sweep(write_sweep(tmp_path, name="lite", budget_steps=2048))
    sw.run_sweep(write_sweep(tmp_path, name="lite", trials=4))  # a larger study resumes: one more trial
    assert [t.number for t in study.get_trials() if t.state.is_finished()] == [0, 1, 2, 3]
    assert len(_run_folders(folder)) == 4

    best = max(study.get_trials(), key=lambda t: t.value)
    out = sw.write_best(write_sweep(tmp_path, name="lite", trials=4), tmp_path / "best.yaml")
    text = out.read_text()
    assert text.startswith(f"# best of sweep lite: trial {best.number}")
    data = yaml.safe_load(text)
    assert data["ppo"]["learning_rate"] == best.params["ppo.learning_rate"]
    env_cfg = load_env_config(data["env_config"])
    assert env_cfg.reward.search == best.params["env.reward.search"] and env_cfg.episode.duration_s == 3.0
    run = train(out, runs_dir=tmp_path / "again", final_eval=False)  # retrain from the YAML, same seed
    value, _ = sw.validation_objective(run / "best_model.zip", env_cfg, 1, "score")
    assert value == best.value


@pytest.mark.slow
def test_pruned_trials_end_early_with_their_run_folder_saying_so(tmp_path):
    path = write_sweep(tmp_path, name="prune", trials=2, budget_steps=4096,
                       pruner={"kind": "threshold", "lower": 1e9, "warmup_steps": 256})
    folder = sw.run_sweep(path, runs_dir=tmp_path / "runs")
    study = optuna.load_study(study_name="prune", storage=f"sqlite:///{tmp_path / 'runs' / 'sweeps.db'}")
    assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.PRUNED] * 2
    for t in study.get_trials():
        assert sorted(t.intermediate_values) == [0, 256]  # pruned at the first evaluation after the warm-up
        run = Path(t.user_attrs["run_dir"])
        meta = json.loads((run / "meta.json").read_text())
        assert meta["pruned"]["curve"] == [[s, v] for s, v in sorted(t.intermediate_values.items())]
        assert (run / "best_model.zip").is_file() and not (run / "final_model.zip").exists()
    assert "0 complete, 2 pruned" in (folder / "results.md").read_text()
    # one worker draws the same values on every run of a sweep (the sampler is seeded per trial)
    sw.run_sweep(path, runs_dir=tmp_path / "again")
    again = optuna.load_study(study_name="prune", storage=f"sqlite:///{tmp_path / 'again' / 'sweeps.db'}")
    assert [t.params for t in again.get_trials()] == [t.params for t in study.get_trials()]
    assert [t.intermediate_values for t in again.get_trials()] == [t.intermediate_values for t in study.get_trials()]


def _worker(path: Path, url: str, runs: Path, log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sonarfollow.cli", "sweep", "--config", str(path), "--storage", url,
                             "--runs-dir", str(runs)], stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _started(log: Path) -> list[int]:
    return [int(n) for n in re.findall(r"trial (\d+) starts", log.read_text())]


@pytest.mark.slow
def test_two_workers_share_a_postgres_study_and_a_killed_ones_trial_is_retried(tmp_path, postgres_url):
    # the grace leaves a live worker's heartbeat room on a loaded machine; the timeouts are guards
    path = write_sweep(tmp_path, name="pg", trials=6, budget_steps=3072, workers={"heartbeat_s": 1, "grace_s": 6})
    runs = tmp_path / "runs"
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    a, b = _worker(path, postgres_url, runs, logs[0]), _worker(path, postgres_url, runs, logs[1])
    storage = optuna.storages.RDBStorage(postgres_url)  # one connection pool for the polling
    try:
        killed = None
        deadline = time.monotonic() + 240
        while killed is None:  # A in the middle of a trial: started, evaluated at least once, not done
            assert time.monotonic() < deadline, "worker A never ran a trial"
            assert a.poll() is None, logs[0].read_text()
            try:
                trials = optuna.load_study(study_name="pg", storage=storage).get_trials()
            except KeyError:  # not created yet
                trials = []
            for t in trials:
                if (t.state == optuna.trial.TrialState.RUNNING and t.user_attrs.get("pid") == a.pid
                        and t.intermediate_values):
                    os.kill(a.pid, signal.SIGKILL)
                    killed = t.number
                    break
            time.sleep(0.05)
        a.wait(timeout=10)
        assert b.wait(timeout=600) == 0, logs[1].read_text()
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
                p.wait()

    study = optuna.load_study(study_name="pg", storage=postgres_url)
    trials = {t.number: t for t in study.get_trials()}
    finished = [t for t in trials.values() if t.state in (optuna.trial.TrialState.COMPLETE,
                                                          optuna.trial.TrialState.PRUNED)]
    assert len(finished) == 6 and len(trials) == 7  # the six wanted and the killed one, nothing more
    assert trials[killed].state == optuna.trial.TrialState.FAIL
    (retry,) = [t for t in trials.values()
                if optuna.storages.RetryHeartbeatStaleTrialCallback.retried_trial_number(t) == killed]
    assert retry.state == optuna.trial.TrialState.COMPLETE and retry.params == trials[killed].params
    assert retry.user_attrs["pid"] == b.pid
    started_a, started_b = _started(logs[0]), _started(logs[1])
    assert started_a and started_b and killed in started_a and retry.number in started_b
    assert sorted(started_a + started_b) == sorted(trials)  # every trial run once, by one worker only
    folder = runs / "sweep__pg"
    names = [n.split("__")[1] for n in _run_folders(folder)]
    assert sorted(names) == [f"pg-t{n:04d}" for n in sorted(trials)]  # one run folder per trial
    for t in finished:
        assert (Path(t.user_attrs["run_dir"]) / "final_model.zip").is_file()
    md = (folder / "results.md").read_text()
    assert "6 complete, 0 pruned, 1 failed of 6 wanted" in md
    assert re.search(rf"\| {retry.number} \| complete \|[^\n]*\| {killed} \| ", md)  # the retry names its trial

    rerun = _worker(path, postgres_url, runs, tmp_path / "c.log")  # the killed worker's command again
    assert rerun.wait(timeout=120) == 0
    assert "6/6 trials done" in (tmp_path / "c.log").read_text() and not _started(tmp_path / "c.log")
    assert len(study.get_trials()) == 7


def test_best_of_a_missing_study_and_a_bad_storage_are_errors(tmp_path):
    path = write_sweep(tmp_path, name="none")
    with pytest.raises(FileNotFoundError, match="no study 'none'"):
        sw.write_best(path, tmp_path / "best.yaml", runs_dir=tmp_path)
    assert not (tmp_path / "sweeps.db").exists()  # looking for it created no storage
    with pytest.raises(RuntimeError, match="cannot open the study storage postgresql://u:\\*\\*\\*@127.0.0.1:1/x"):
        sw.run_sweep(path, storage="postgresql://u:secret@127.0.0.1:1/x", runs_dir=tmp_path / "runs")
