"""``sonarfollow bench`` times the batched env beside the single one, in the same run."""

import numpy as np
import pytest

from sonarfollow.envs import bench


@pytest.mark.slow
def test_bench_reports_the_batched_env_against_pendulum(capsys):
    med = bench.main(steps=64, repeats=1, seed=0)
    for n in bench.BATCH_SIZES:
        assert med[f"batched x{n}"] > 0
    out = capsys.readouterr().out
    assert "batched x64" in out and "per batched call of 64" in out and "x Pendulum-v1" in out


def test_time_vector_counts_every_sub_env(monkeypatch):
    from sonarfollow.envs.batch import SonarFollowVectorEnv

    venv = SonarFollowVectorEnv(4)
    calls = []
    real = venv.step
    monkeypatch.setattr(venv, "step", lambda a: calls.append(a.shape) or real(a))
    rate = bench._time_vector(venv, 10, 0)  # 10 env steps of 4 envs: 2 calls
    assert calls == [(4, 2), (4, 2)] and rate > 0


def test_the_bench_times_what_a_users_make_vec_builds():
    """One batched path: the bench's batched env is gymnasium.make_vec's, stepped through its
    public step (Gymnasium's dict infos), not an internal shortcut."""
    import gymnasium as gym

    mine = bench.make_vec(4)
    users = gym.make_vec("SonarFollow-v0", num_envs=4, vectorization_mode="vector_entry_point")
    assert type(mine) is type(users)
    a = np.zeros((4, 2), np.float32)
    mine.reset(seed=3), users.reset(seed=3)
    for _ in range(3):
        o1, r1, *_ , i1 = mine.step(a)
        o2, r2, *_ , i2 = users.step(a)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and sorted(i1) == sorted(i2)
