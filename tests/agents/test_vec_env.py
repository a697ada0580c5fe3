"""The SB3 adapter of the batched env: what make_vec_env + DummyVecEnv give, bit for bit, for
the same actions — plain and with the asymmetric critic's privileged observation."""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sonarfollow.agents.asymmetric import PrivilegedObservation
from sonarfollow.training.vec_env import BatchedVecEnv, SubprocBatchedVecEnv
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv


@pytest.mark.slow
@pytest.mark.parametrize("priv, workers", [(False, 0), (True, 0), (True, 2)])
def test_adapter_matches_make_vec_env(priv, workers):
    """workers 0: BatchedVecEnv in this process; else SubprocBatchedVecEnv with that many."""
    cfg = load_env_config(None, {"episode": {"duration_s": 1.5}})
    n, seed, steps = 3, 40, 60
    ref = make_vec_env(SonarFollowEnv, n_envs=n, seed=seed, env_kwargs={"config": cfg}, vec_env_cls=DummyVecEnv,
                       wrapper_class=PrivilegedObservation if priv else None)
    ours = (SubprocBatchedVecEnv(n, workers, config=cfg, privileged=priv) if workers
            else BatchedVecEnv(n, config=cfg, privileged=priv))
    ours.seed(seed)
    assert ours.observation_space == ref.observation_space and ours.action_space == ref.action_space
    assert np.array_equal(ours.reset(), ref.reset())
    acts = np.random.default_rng(3).uniform(-0.3, 1.0, (steps, n, 2)).astype(np.float32)
    dones = 0
    for a in acts:
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = ours.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r2.dtype == r1.dtype and o2.dtype == o1.dtype
        for x, y in zip(i1, i2):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"] and x["gap_m"] == y["gap_m"]
            if "terminal_observation" in x:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
                assert x["episode"]["r"] == y["episode"]["r"] and x["episode"]["l"] == y["episode"]["l"]
            else:
                assert "terminal_observation" not in y and "episode" not in y
        dones += int(d1.sum())
    assert dones >= n
    # the action spaces are seeded alike too (PPO does not sample them; other users may)
    assert np.array_equal(ours.get_attr("action_space")[1].sample(), ref.get_attr("action_space")[1].sample())
    ref.close()
    ours.close()


def test_adapter_trains_with_ppo():
    from stable_baselines3 import PPO

    venv = BatchedVecEnv(2, overrides={"episode": {"duration_s": 1.0}})
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    model.learn(128)
    assert model.num_timesteps == 128
    venv.close()


def test_step_wait_without_step_async_is_an_error():
    venv = BatchedVecEnv(1)
    venv.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()


def test_train_config_takes_vec_env_and_refuses_others():
    from sonarfollow.training.train import load_train_config
    from sonarfollow.common.config import ConfigError

    assert load_train_config(None, {"vec_env": "batched"}).vec_env == "batched"
    with pytest.raises(ConfigError, match="vec_env"):
        load_train_config(None, {"vec_env": "threads"})


def test_subproc_batch_refuses_bad_workers_and_closes_its_processes():
    with pytest.raises(ValueError, match="workers"):
        SubprocBatchedVecEnv(2, workers=3)
    with pytest.raises(ValueError, match="workers"):
        SubprocBatchedVecEnv(2, workers=0)
    venv = SubprocBatchedVecEnv(3, workers=2)
    assert venv.sizes == [2, 1]
    venv.seed(0)
    venv.reset()
    assert venv.get_attr("steps", indices=[2]) == [0]
    procs = list(venv.processes)
    venv.close()
    assert all(not p.is_alive() for p in procs)
