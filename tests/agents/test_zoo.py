"""RL Baselines3 Zoo as a client: its training with the repo's hyper-parameter file, then
``sonarfollow evaluate`` and ``sonarfollow export`` on what it saved."""

import subprocess
import sys

import pytest
import yaml

from sonarfollow.common.jsonio import read_json

from sonarfollow.common.paths import CONFIG_DIR  # noqa: E402
ZOO_CONF = CONFIG_DIR / "zoo" / "ppo.yml"


def test_zoo_file_matches_the_training_config():
    """One set of PPO settings: the Zoo's file says what configs/train/ppo.yaml says."""
    import torch

    from sonarfollow.training.train import load_train_config, ppo_kwargs

    zoo = yaml.safe_load(ZOO_CONF.read_text())["SonarFollow-v0"]
    cfg = load_train_config()
    for k, v in ppo_kwargs(cfg.ppo).items():  # SB3's arguments (a constant rate: the Zoo file's float)
        assert zoo[k] == v, k
    assert zoo["n_envs"] == cfg.n_envs and zoo["n_timesteps"] == cfg.total_timesteps and zoo["normalize"] is False
    kw = eval(zoo["policy_kwargs"], {"nn": torch.nn})  # as the Zoo evaluates it
    assert kw["net_arch"] == {"pi": list(cfg.policy.actor), "vf": list(cfg.policy.critic)}
    assert kw["activation_fn"] is torch.nn.ReLU and kw["log_std_init"] == cfg.policy.log_std_init


@pytest.mark.slow
@pytest.mark.parametrize("normalize", [False, True], ids=["as-shipped", "vecnormalize"])
def test_zoo_trains_then_sonarfollow_evaluates_and_exports(tmp_path, normalize):
    pytest.importorskip("rl_zoo3", reason="the zoo extra: pip install 'sonarfollow[zoo]'")
    logs = tmp_path / "logs"
    tiny = ["n_envs:2", "n_steps:256", "batch_size:256", "n_epochs:1", f"normalize:{normalize}"]
    res = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "SonarFollow-v0",
                          "--gym-packages", "sonarfollow", "-conf", str(ZOO_CONF), "-n", "2048", "--seed", "0",
                          "--eval-freq", "-1", "-f", str(logs), "--hyperparams", *tiny],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    run = logs / "ppo" / "SonarFollow-v0_1"
    assert (run / "SonarFollow-v0.zip").is_file()
    assert (run / "SonarFollow-v0" / "vecnormalize.pkl").is_file() == normalize

    env_yaml = tmp_path / "short.yaml"
    env_yaml.write_text("episode:\n  duration_s: 2.0\n")
    cli = [sys.executable, "-m", "sonarfollow.cli"]
    ev = subprocess.run([*cli, "evaluate", "--agent", str(run), "--seeds", "1", "--workers", "1",
                         "--env-config", str(env_yaml), "--out", str(tmp_path / "eval")],
                        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert ev.returncode == 0, ev.stderr[-2000:]
    metrics = read_json(tmp_path / "eval" / "metrics.json")["metrics"]["overall"]
    from sonarfollow.envs.config import SCENARIOS

    assert metrics["episodes"] == len(SCENARIOS)
    # post-training quantisation: what is tested here is that the zoo's model exports (QAT, the
    # default, is tested in tests/export/test_qat.py and by the shipped policy's re-export)
    ex = subprocess.run([*cli, "export", "--model", str(run), "--out", str(tmp_path / "export"), "--qat", "off"],
                        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert ex.returncode == 0, ex.stderr[-2000:]
    meta = read_json(tmp_path / "export" / "policy.json")
    assert meta["sizes"] == [12, 16, 16, 2] and meta["error_rollouts"]["max"] < 0.05
