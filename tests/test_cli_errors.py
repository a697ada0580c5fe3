"""Every subcommand, given bad input, ends in exactly one line on stderr and exit 2 — never a
traceback, never a broken process pool, never an ``Exception ignored`` — and the parallel
evaluation says what the serial one says."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

def sonarfollow(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sonarfollow.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def shown_lines(stderr: str) -> list[str]:
    """What a terminal shows: progress bars redraw with \\r and are cleared (leave=False)."""
    lines = [ln.rsplit("\r", 1)[-1].strip() for ln in stderr.split("\n")]
    return [ln for ln in lines if ln]


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    """Bad inputs on disk: models of the wrong kind, damaged run folders, blocked outputs."""
    import torch
    from stable_baselines3 import PPO, SAC

    from sonarfollow.training.train import load_train_config
    from sonarfollow.envs.config import load_env_config
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    d = tmp_path_factory.mktemp("bad")
    tiny = {"net_arch": [4]}  # copied per model: SB3 adds its own keys to the dict
    SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(tiny), buffer_size=100, device="cpu").save(d / "sac.zip")
    PPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(tiny), n_steps=64, batch_size=64, device="cpu").save(d / "pendulum.zip")
    short = load_env_config(overrides={"observation": {"history": 2}})
    PPO("MlpPolicy", SonarFollowEnv(short), policy_kwargs={**tiny, "activation_fn": torch.nn.ReLU}, n_steps=64,
        batch_size=64, device="cpu").save(d / "history2.zip")
    (d / "garbage.zip").write_bytes(b"not a zip")
    (d / "a_file").write_text("in the way")
    (d / "typo_env.yaml").write_text("robot:\n  mas_kg: 2.0\n")
    (d / "typo_train.yaml").write_text("ppo:\n  gama: 0.9\n")
    run = d / "damaged_run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({"train": load_train_config().model_dump(mode="json"),
                                                     "env": load_env_config().model_dump(mode="json")}))
    (run / "checkpoints" / "latest.zip").write_bytes(b"")
    (run / "checkpoints" / "state.json").write_text('{"num_timesteps": 64,\n')  # cut off mid-write
    (run / "meta.json").write_text(json.dumps({"commit": "x"}))
    # a run killed before its end: a model all the same, its meta.json still says running (the
    # model unreadable: the refusal comes before any load, and were it not there, ship could not
    # export it over the shipped policy)
    unfinished = d / "unfinished_run"
    unfinished.mkdir()
    (unfinished / "config.yaml").write_text((run / "config.yaml").read_text())
    (unfinished / "best_model.zip").write_bytes(b"not a zip")
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (unfinished / "meta.json").write_text(json.dumps({"commit": "x", "seed": 0, "status": "running", "pid": gone.pid,
                                                      "pid_start": "1", "host": socket.gethostname()}))
    return d


PARALLEL = ("--seeds", "2", "--workers", "2")  # 14 episodes on 2 processes: the pool path
CASES = {
    "bench --steps 0": (["bench", "--steps", "0"], "--steps: 0 must be at least 1"),
    "evaluate unknown agent": (["evaluate", "--agent", "nope", *PARALLEL], "model not found: nope"),
    "evaluate missing file": (["evaluate", "--agent", "{d}/missing.zip", *PARALLEL], "model not found"),
    "evaluate garbage zip": (["evaluate", "--agent", "{d}/garbage.zip", *PARALLEL], "is not a readable PPO model"),
    "evaluate SAC zip": (["evaluate", "--agent", "{d}/sac.zip", *PARALLEL], "only PPO or A2C actor-critic"),
    "evaluate Pendulum zip": (["evaluate", "--agent", "{d}/pendulum.zip", *PARALLEL], "outputs 1 values; the robot takes 2"),
    "evaluate wrong observation size": (["evaluate", "--agent", "{d}/history2.zip", *PARALLEL],
                                        "takes 10 observation values; this env config gives 12"),
    "evaluate missing ELF": (["evaluate", "--agent", "firmware:/nope.elf", *PARALLEL], "firmware ELF not found: /nope.elf"),
    "evaluate env config typo": (["evaluate", "--env-config", "{d}/typo_env.yaml"], "robot.mas_kg: unknown key"),
    "evaluate --seeds 0": (["evaluate", "--seeds", "0"], "--seeds: 0 must be at least 1"),
    "train missing config": (["train", "--config", "{d}/nope.yaml"], "configuration file not found"),
    "train config typo": (["train", "--config", "{d}/typo_train.yaml"], "ppo.gama: unknown key"),
    "train --steps 0": (["train", "--steps", "0"], "--steps: 0 must be at least 1"),
    "train resume not a run": (["train", "--resume", "{d}"], "is not a run folder"),
    "train resume broken state": (["train", "--resume", "{d}/damaged_run"], "damaged_run/checkpoints/state.json is unreadable"),
    "export garbage model": (["export", "--model", "{d}/garbage.zip", "--out", "{d}/out"], "is not a readable PPO model"),
    "export out is a file": (["export", "--out", "{d}/a_file"], "a_file is a file"),
    "export --qat bad value": (["export", "--qat", "maybe", "--out", "{d}/out"], "argument --qat: invalid choice: 'maybe'"),
    "export --qat with onnx": (["export", "--format", "onnx", "--qat", "on", "--out", "{d}/out"],
                               "--qat applies to the int8 C export"),
    "evaluate unknown int8 kind": (["evaluate", "--agent", "int8-fast:{d}/history2.zip", *PARALLEL],
                                   "int8-qat[:MODEL] or int8-ptq[:MODEL]"),
    "run missing config": (["run", "--config", "{d}/nope.yaml"], "configuration file not found"),
    "run unknown stage": (["run", "--stage", "nope", "--out", "{d}/pipe"], "unknown stage 'nope'"),
    "ship not a run": (["ship", "{d}/nope"], "model not found"),
    "int8-check no perturbation": (["int8-check", "--model", "{d}/history2.zip", "--perturbations", "0"],
                                   "perturbations must be an integer in 1..20"),
    "int8-check too many seeds": (["int8-check", "--model", "{d}/history2.zip", "--seeds", "0"],
                                  "seeds must be an integer in 1..100"),
    "compare too many seeds": (["compare", "a={d}/history2.zip", "--seeds", "101"], "seeds must be an integer in 1..100"),
    "int8-check garbage zip": (["int8-check", "--model", "{d}/garbage.zip"], "is not a readable PPO model"),
    "sensitivity unknown range": (["sensitivity", "--agent", "s-path", "--ranges", "mass"],
                                  "'mass' is not a range randomized.yaml spreads"),
    "sensitivity too many seeds": (["sensitivity", "--agent", "s-path", "--seeds", "101"],
                                   "seeds must be an integer in 1..100"),
    "teacher garbage init": (["teacher", "--init", "{d}/garbage.zip", "--out", "{d}/t"], "is not a readable PPO model"),
    "teacher repeated seed": (["teacher", "--seeds", "0,0", "--out", "{d}/t"], "seeds must be distinct"),
    "teacher bad seeds": (["teacher", "--seeds", "0,x", "--out", "{d}/t"], "--seeds takes comma-separated integers"),
    "compare without a name": (["compare", "{d}/history2.zip"], "is not NAME=RUN[,RUN...]"),
    "compare missing run": (["compare", "a={d}/nope"], "a: no run or model at"),
    "compare missing env config": (["compare", "a={d}/history2.zip", "--env-config", "{d}/nope.yaml"],
                                   "configuration file not found"),
}
UNFINISHED = "{d}/unfinished_run is not finished (status: killed?, pid "
for name, args in {  # every command that takes a model refuses one of an unfinished run, naming it
    "evaluate": ["evaluate", "--agent", "{d}/unfinished_run"],
    "evaluate int8": ["evaluate", "--agent", "int8:{d}/unfinished_run/best_model.zip"],
    "export": ["export", "--model", "{d}/unfinished_run/best_model.zip", "--out", "{d}/out"],
    "int8-check": ["int8-check", "--model", "{d}/unfinished_run"],
    "compare": ["compare", "a={d}/history2.zip", "b={d}/history2.zip,{d}/unfinished_run"],
    "sensitivity": ["sensitivity", "--agent", "{d}/unfinished_run"],
    "replay": ["replay", "{d}/nope.csv", "--model", "{d}/unfinished_run"],
    "teacher": ["teacher", "--init", "{d}/unfinished_run", "--out", "{d}/t"],
    "ship": ["ship", "{d}/unfinished_run"],
}.items():
    CASES[f"{name} unfinished run"] = (args, UNFINISHED)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_and_exit_2(bad, case):
    args, expected = CASES[case]
    res = sonarfollow(*[a.format(d=bad) for a in args], cwd=bad)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"sonarfollow {args[0]}: error: ") and expected.format(d=bad) in lines[0], lines[0]
    if expected == UNFINISHED:
        assert lines[0].endswith("pass --allow-unfinished to use it anyway"), lines[0]
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr
    assert "terminated abruptly" not in res.stderr


@pytest.mark.slow
def test_parallel_and_serial_evaluation_say_the_same(bad):
    serial = sonarfollow("evaluate", "--agent", f"{bad}/garbage.zip", "--seeds", "1", "--workers", "1", cwd=bad)
    parallel = sonarfollow("evaluate", "--agent", f"{bad}/garbage.zip", *PARALLEL, cwd=bad)
    assert shown_lines(serial.stderr) == shown_lines(parallel.stderr)


@pytest.mark.slow
def test_debug_shows_the_traceback(bad):
    res = sonarfollow("--debug", "evaluate", "--agent", f"{bad}/garbage.zip", "--seeds", "1", cwd=bad)
    assert res.returncode == 2 and "Traceback" in res.stderr
    assert shown_lines(res.stderr)[-1].startswith("sonarfollow evaluate: error:")


@pytest.mark.slow
def test_a_pool_worker_error_is_the_serial_exception(tmp_path):
    """The pool path itself (the CLI checks most inputs in the parent first): a worker whose
    agent cannot be built hands the parent the very exception, not a broken pool."""
    import os
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from sonarfollow.evaluation import evaluate as ev
    from sonarfollow.export.actor import ModelError
    from sonarfollow.envs.config import load_env_config

    bad_model = tmp_path / "garbage.zip"
    bad_model.write_bytes(b"not a zip")
    cfg_json = load_env_config().model_dump_json()
    with pytest.raises(ModelError) as serial:
        ev._init_worker(str(bad_model), cfg_json, {})
    ev._WORKER.clear()
    with ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=ev._init_pool_worker,
                             initargs=(os.getpid(), str(bad_model), cfg_json, {})) as pool:
        with pytest.raises(ModelError) as parallel:
            pool.submit(ev._worker_episode, ("cruise", 0)).result()
    assert str(parallel.value) == str(serial.value)


# (tiny budgets: were a bad value taken, the training would be short, not a 3 M-step run)
TINY_TRAIN = {"total_timesteps": 256, "n_envs": 1, "checkpoint_interval_steps": 256, "nominal_ramp_steps": 0,
              "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1}, "behaviour_cloning": {"enabled": False},
              "eval": {"interval_steps": 256, "seeds": 1, "final_seeds": 1, "finalists": 1}}


@pytest.mark.parametrize("bad_value, key, says", [
    ({"ppo": {"n_epochs": "4"}}, "ppo.n_epochs", "a number, not the text '4'"),
    ({"behaviour_cloning": {"enabled": "yes"}}, "behaviour_cloning.enabled", "true or false, not 'yes'"),
    ({"seed": True}, "seed", "a whole number, not the boolean true"),
    ({"n_envs": 2.0}, "n_envs", "a whole number, not 2.0"),
    ({"ppo": {"learning_rate": float("inf")}}, "ppo.learning_rate", "finite number"),
    ({"ppo": {"gae_lambda": 1.5}}, "ppo.gae_lambda", "less than or equal to 1"),
], ids=lambda v: next(iter(v)) if isinstance(v, dict) else None)
@pytest.mark.slow
def test_a_training_config_of_the_wrong_type_is_refused_before_any_run_folder(tmp_path, bad_value, key, says):
    from sonarfollow.common.config import deep_merge

    conf = tmp_path / "bad.yaml"
    conf.write_text(yaml.safe_dump(deep_merge(TINY_TRAIN, bad_value)))
    res = sonarfollow("train", "--config", str(conf), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith(f"sonarfollow train: error: invalid configuration {conf}: {key}: "), lines[0]
    assert says in lines[0], lines[0]
    assert not (tmp_path / "runs").exists()


MODEL_COMMANDS = {  # every command that loads a model file, with what it needs to parse
    "evaluate": [], "train": [], "export": ["--out", "x"], "run": [], "compare": ["a=b"], "int8-check": [],
    "sensitivity": [], "teacher": [], "ship": ["RUN"], "replay": ["log.csv"], "fidelity": [],
}


@pytest.mark.parametrize("command", MODEL_COMMANDS)
def test_every_command_that_loads_a_model_takes_trust_model(command, monkeypatch):
    from sonarfollow import cli
    from sonarfollow.export.actor import TRUST_MODEL_ENV

    monkeypatch.setenv(TRUST_MODEL_ENV, "")  # restored (unset) after the test, whatever check_models sets
    monkeypatch.delenv(TRUST_MODEL_ENV)
    args = cli.build_parser().parse_args([command, *MODEL_COMMANDS[command]])
    assert args.trust_model is False
    args = cli.build_parser().parse_args([command, *MODEL_COMMANDS[command], "--trust-model"])
    cli.check_models(args)
    assert args.trust_model is True and os.environ[TRUST_MODEL_ENV] == "1"  # seen by worker processes too
    takes_unfinished = command not in ("train", "run")  # train --resume is the way to finish one
    assert hasattr(args, "allow_unfinished") == takes_unfinished
