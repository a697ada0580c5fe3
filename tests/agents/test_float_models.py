"""The float evaluation takes any SB3 actor-critic MLP whose observation fits (tanh, any width),
with VecNormalize statistics applied when they are saved beside the model; the export folds
them into the first layer, or refuses."""

import pickle

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sonarfollow.export.actor import ModelError, fold_normalisation, load_actor
from sonarfollow.evaluation.evaluate import run_suite
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export import export as ex

pytestmark = pytest.mark.torch_numerics  # run again by `make test` under another numeric configuration

N_OBS = SonarFollowEnv().observation_space.shape[0]


@pytest.fixture(scope="module")
def zoo_default_model(tmp_path_factory):
    """What RL Zoo trains by default: 64×64 tanh."""
    path = tmp_path_factory.mktemp("tanh") / "model.zip"
    PPO("MlpPolicy", SonarFollowEnv(), n_steps=64, batch_size=64, device="cpu", seed=0).save(path)
    return path


@pytest.mark.slow
def test_a_64x64_tanh_policy_evaluates_as_float(zoo_default_model):
    actor = load_actor(zoo_default_model)
    assert actor.activation == "tanh" and actor.sizes == [N_OBS, 64, 64, 2]
    cfg = load_env_config(overrides={"episode": {"duration_s": 1.0}})
    eps = run_suite(str(zoo_default_model), cfg, seeds=1, workers=1, progress=False)
    assert len(eps) == len(cfg.episode.scenarios) and all(e.steps > 0 for e in eps)
    with pytest.raises(ModelError, match="activation 'tanh' is not supported by the int8 kernel"):
        ex.export_c(zoo_default_model, zoo_default_model.parent / "out")


def _model_with_vecnormalize(folder, clip_obs=1e3):
    venv = VecNormalize(DummyVecEnv([SonarFollowEnv]), norm_reward=False, clip_obs=clip_obs)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, device="cpu", seed=1,
                policy_kwargs={"net_arch": [16, 16], "activation_fn": torch.nn.ReLU})
    rng = np.random.default_rng(0)
    venv.obs_rms.mean = rng.uniform(0.3, 0.7, N_OBS)
    venv.obs_rms.var = rng.uniform(0.01, 0.2, N_OBS)
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    return model, venv


@pytest.mark.slow
def test_vecnormalize_beside_the_model_is_applied_and_folded(tmp_path):
    model, venv = _model_with_vecnormalize(tmp_path)
    obs = np.random.default_rng(2).uniform(0, 1, (64, N_OBS)).astype(np.float32)
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)  # SB3's own path
    actor = load_actor(tmp_path / "model.zip")
    np.testing.assert_allclose(actor.act(obs), np.clip(want, -1, 1), atol=1e-5)
    np.testing.assert_allclose(fold_normalisation(actor).act(obs), actor.act(obs), atol=1e-5)
    meta = ex.export_c(tmp_path / "model.zip", tmp_path / "out")  # int8 from the folded actor
    assert meta["error_rollouts"]["max"] < 0.05


def test_vecnormalize_whose_clip_binds_is_refused_for_export(tmp_path):
    _model_with_vecnormalize(tmp_path, clip_obs=1.0)
    load_actor(tmp_path / "model.zip")  # the float evaluation applies the clip exactly
    with pytest.raises(ModelError, match="VecNormalize clips observations at ±1 inside the observation space"):
        ex.export_c(tmp_path / "model.zip", tmp_path / "out")


def test_unreadable_vecnormalize_is_refused_loudly(tmp_path, zoo_default_model):
    (tmp_path / "model.zip").write_bytes(zoo_default_model.read_bytes())
    (tmp_path / "vecnormalize.pkl").write_bytes(pickle.dumps({"not": "statistics"}))
    with pytest.raises(ModelError, match="vecnormalize.pkl is not readable VecNormalize statistics"):
        load_actor(tmp_path / "model.zip")
