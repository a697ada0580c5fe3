"""``sonarfollow bench``: its figures, the Pendulum-v1 yardstick and the firmware-in-the-loop
timing (figures only: a timing is never asserted against a goal here)."""

import pytest

from sonarfollow.evaluation import firmware_bench as firmware_agent
from sonarfollow.envs import bench


def test_bench_times_every_candidate_and_pendulum_in_one_run(capsys):
    out = bench.main(steps=40, repeats=2, seed=0)
    assert set(out) >= {"gym.make", "raw env", "floor", bench.YARDSTICK}
    assert all(v > 0 for v in out.values())
    text = capsys.readouterr().out
    assert f"1.000 x {bench.YARDSTICK}" in text  # the yardstick against itself
    ratio = out["gym.make"] / out[bench.YARDSTICK]
    assert f"{ratio:6.3f} x {bench.YARDSTICK}" in text


@pytest.mark.parametrize("kw", [{"steps": 0}, {"repeats": 0}])
def test_bench_refuses_empty_budgets(kw):
    with pytest.raises(ValueError, match="steps >= 1 and repeats >= 1"):
        bench.run_bench(**{"steps": 10, "repeats": 1, **kw})


def test_firmware_bench_reports_wall_and_cpu_of_a_full_episode(harness):
    fw = firmware_agent.bench_firmware(episodes=1)
    assert fw["episode_s"] == 30.0
    assert fw["wall_per_episode_s"] > 0 and fw["sim_per_wall"] > 0
    # the harness's CPU is counted (it is waited for), and is part of the total
    assert 0 < fw["harness_cpu_per_episode_s"] < fw["cpu_per_episode_s"]
    with pytest.raises(ValueError, match="episodes >= 1"):
        firmware_agent.bench_firmware(episodes=0)
    with pytest.raises(ValueError, match="worker counts must be >= 1"):
        firmware_agent.bench_firmware(episodes=1, suite_workers=(0,))
