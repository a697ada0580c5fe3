"""The env's trajectories are those recorded before the compiled physics core (``golden.py``):
every observation, reward, pose, velocity and energy bit for bit, on every case."""

import dataclasses
import json
import os
import math

import pytest

from sonarfollow.envs import core, robot

from tests.envs.golden import CASES, GOLDEN, rollout_digest

RECORDED = json.loads(GOLDEN.read_text())


def test_every_case_has_a_recording():
    assert sorted(RECORDED) == sorted(CASES)


CORES = ["python", pytest.param("compiled", marks=pytest.mark.skipif(  # make test requires it: no skip there
    core.compiled is None and os.environ.get(core.CORE_ENV) != "compiled",
    reason=f"the compiled core is {core.ERROR} (make core builds it)"))]


@pytest.mark.parametrize("which", CORES)
@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectory_is_the_recorded_one_bit_for_bit(name, which, monkeypatch):
    """Either core: the Python reference and the compiled one both reproduce the recording."""
    monkeypatch.setenv(core.CORE_ENV, which)
    got = rollout_digest(name)
    want = RECORDED[name]
    assert got["follower_pose"] == want["follower_pose"] and got["energy_j"] == want["energy_j"], name
    assert got == want, f"{name}: the rollout's digest changed (same end pose; some step differs)"


def test_the_digest_sees_a_one_ulp_change(monkeypatch):
    """The check can fail: one ulp more on the follower's mass changes the digest."""
    name = "nominal/s_curve"
    before = rollout_digest(name, steps=60)["sha256"]
    make = robot.make_params

    def heavier(cfg, *a, **k):
        p = make(cfg, *a, **k)
        return dataclasses.replace(p, mass_kg=math.nextafter(p.mass_kg, math.inf))

    monkeypatch.setattr(robot, "make_params", heavier)
    assert rollout_digest(name, steps=60)["sha256"] != before
