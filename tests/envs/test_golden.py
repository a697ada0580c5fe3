"""The env's trajectories are those recorded before the compiled physics core (``golden.py``):
every observation, reward, pose, velocity and energy bit for bit, on every case, where the float
environment (libm, pymunk, NumPy) is the recording's; within ``TOLERANCE`` at the end everywhere."""

import dataclasses
import json
import os
import math

import pytest

from sonarfollow.envs import core, robot

from tests.envs.golden import CASES, FINGERPRINT_KEY, GOLDEN, TOLERANCE, fingerprint, rollout_digest

pytestmark = pytest.mark.core  # the compiled core against its Python reference

RECORDED = json.loads(GOLDEN.read_text())
RECORDED_ON = RECORDED.pop(FINGERPRINT_KEY)


def test_every_case_has_a_recording():
    assert sorted(RECORDED) == sorted(CASES)


CORES = ["python", pytest.param("compiled", marks=pytest.mark.skipif(  # make test requires it: no skip there
    core.compiled is None and os.environ.get(core.CORE_ENV) != "compiled",
    reason=f"the compiled core is {core.ERROR} (make core builds it)"))]


@pytest.mark.slow
@pytest.mark.parametrize("which", CORES)
@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectory_is_the_recorded_one(name, which, monkeypatch):
    """Either core, on any machine: the same resets and collisions, the end pose and energy
    within TOLERANCE; and bit for bit where the float environment is the recording's."""
    monkeypatch.setenv(core.CORE_ENV, which)
    got, want = rollout_digest(name), RECORDED[name]
    assert (got["resets"], got["collisions"]) == (want["resets"], want["collisions"]), name
    assert got["follower_pose"] == pytest.approx(want["follower_pose"], rel=0, abs=TOLERANCE), name
    assert got["energy_j"] == pytest.approx(want["energy_j"], rel=0, abs=TOLERANCE), name
    if fingerprint() != RECORDED_ON:
        pytest.skip(f"within {TOLERANCE:g} of the recording; bit for bit not checked: recorded on {RECORDED_ON}, "
                    f"this machine is {fingerprint()} (other libm/pymunk/NumPy doubles; the compiled-vs-Python "
                    "check, test_core.py, runs here)")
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
