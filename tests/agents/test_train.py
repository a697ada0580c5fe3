"""PPO training: smoke run, resume after a kill, exportable actor, config errors."""

import json

import numpy as np
import pytest

from sonarfollow.agents import train as tr
from sonarfollow.agents.actor import MAX_HIDDEN_LAYERS, MAX_WIDTH, load_actor
from sonarfollow.agents.ppo import PolicyAgent
from sonarfollow.envs.config import ConfigError

TINY = {
    "total_timesteps": 1024, "n_envs": 2, "checkpoint_interval_steps": 512,
    "ppo": {"n_steps": 256, "batch_size": 128, "n_epochs": 1},
    "behaviour_cloning": {"episodes": 2, "epochs": 2, "dagger_iterations": 1, "critic_warmup_steps": 256},
    "eval": {"interval_steps": 512, "seeds": 1, "final_seeds": 1},
}


@pytest.fixture
def short_env(tmp_path):
    p = tmp_path / "env.yaml"
    p.write_text("episode:\n  duration_s: 2.0\n")
    return str(p)


def test_smoke_run_produces_a_model_that_loads_and_acts(tmp_path, short_env):
    run = tr.train(overrides={**TINY, "env_config": short_env}, runs_dir=tmp_path / "runs", final_eval=False)
    assert run.name.startswith("SonarFollow-v0__ppo__0__")
    for f in ("config.yaml", "meta.json", "best_model.zip", "final_model.zip", "checkpoints/latest.zip"):
        assert (run / f).exists(), f
    assert list((run / "tb").rglob("events.*"))
    agent = PolicyAgent.load(run)
    a = agent.act(np.full(8, 0.5, np.float32))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    actor = load_actor(run / "best_model.zip")
    assert len(actor.sizes) - 2 <= MAX_HIDDEN_LAYERS and max(actor.sizes[1:-1]) <= MAX_WIDTH
    assert actor.activation == "relu"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["steps"] >= 1024 and meta["curve"]


def test_resume_continues_a_killed_run(tmp_path, short_env, monkeypatch):
    real_json = tr._atomic_json

    def write_then_die(data, path):
        real_json(data, path)
        if path.name == "state.json":
            raise KeyboardInterrupt  # the process is killed right after its first checkpoint

    monkeypatch.setattr(tr, "_atomic_json", write_then_die)
    with pytest.raises(KeyboardInterrupt):
        tr.train(overrides={**TINY, "env_config": short_env, "total_timesteps": 2048}, runs_dir=tmp_path / "runs",
                 final_eval=False)
    monkeypatch.setattr(tr, "_atomic_json", real_json)
    (run,) = list((tmp_path / "runs").iterdir())
    state = json.loads((run / "checkpoints" / "state.json").read_text())
    assert 0 < state["num_timesteps"] < 2048
    assert not (run / "final_model.zip").exists()
    tr.train(resume=run, final_eval=False)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["steps"] >= 2048 and (run / "final_model.zip").exists()


@pytest.mark.parametrize("overrides, match", [
    ({"policy": {"actor": [64, 64], "critic": [64], "log_std_init": -1}}, "at most 2 hidden layers of 1..32"),
    ({"policy": {"actor": [16, 16, 16], "critic": [64], "log_std_init": -1}}, "at most 2"),
    ({"ppo": {"learning_rate": -1.0}}, r"ppo\.learning_rate"),
    ({"n_envz": 4}, "n_envz: unknown key"),
])
def test_bad_config_fails_before_training(tmp_path, overrides, match):
    with pytest.raises(ConfigError, match=match):
        tr.train(overrides=overrides, runs_dir=tmp_path)
    assert not list(tmp_path.iterdir())  # nothing was created


def test_resume_of_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        tr.train(resume=tmp_path)
