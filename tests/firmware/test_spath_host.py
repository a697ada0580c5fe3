"""The firmware's integer S-path controller, built for the host (with UBSan), against the Python
controller it ports: same geometry, and the same commands along real episodes."""

import math

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import EVAL_SEED_BASE
from sonarfollow.agents.s_path import SPathAgent, triangulate
from sonarfollow.envs.config import SCENARIOS
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.agents.firmware_host import CSPath
from tests.firmware.conftest import spath_params

SUB = spath_params()["SUB"]  # units per mm
BASELINE_M = spath_params()["BASELINE_MM"] / 1000


@pytest.fixture(scope="module")
def cspath():
    return CSPath()


def test_integer_triangulation_matches_the_python_geometry(cspath):
    rng = np.random.default_rng(0)
    unit = 1e-3 / SUB
    half = BASELINE_M / 2
    checked = 0
    for _ in range(3000):
        # ahead, up to twice the bearing the controller accepts (beyond, forward from the
        # cosine rule degrades as c / fwd in any arithmetic: c = dL·cos α nears dL)
        fwd = rng.uniform(0.05, 3.8)
        lat = fwd * math.tan(math.radians(rng.uniform(-25, 25)))
        dl = round(math.hypot(fwd, lat - half) / unit)
        dr = round(math.hypot(fwd, lat + half) / unit)
        want = triangulate(dl * unit, dr * unit, BASELINE_M)
        got = cspath.triangulate(dl, dr)
        assert want is not None and got is not None, (dl, dr)
        # integer division, floor square root: within two units (half a millimetre)
        assert abs(got[0] - want[0] / unit) <= 2 and abs(got[1] - want[1] / unit) <= 2, (dl, dr, got, want)
        checked += 1
    # no triangle: one range missing, or the two differ by more than the baseline
    b = round(BASELINE_M / unit)
    for dl, dr in ((0, 2000), (2000, 0), (2000, 2000 + b + 1), (2000 + b + 1, 2000)):
        assert cspath.triangulate(dl, dr) is None and triangulate(dl * unit or math.inf, dr * unit or math.inf,
                                                                    BASELINE_M) is None
    assert checked == 3000


def test_integer_s_path_commands_follow_the_python_controller(cspath):
    """Replay episodes driven by the Python controller through the integer one: the commands
    agree to about one PWM count (the Python duty × 255). What is left is rounding, and the
    controller's own switch at d = d_safe (drive on vs. turn in place) falling on the other
    side of a rounded range now and then."""
    errs = []
    for scenario in SCENARIOS:
        env = SonarFollowEnv(scenario=scenario)
        agent = SPathAgent.from_config(env.cfg)
        obs, info = env.reset(seed=EVAL_SEED_BASE)
        agent.reset()
        cspath.reset()
        for _ in range(500):
            action = agent.act(obs)
            errs.append(np.abs(np.array(cspath.step(*info["ticks"])) - action * 255))
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
    e = np.concatenate(errs)
    print(f"|PWM(C) - 255·duty(Python)| over {len(e)}: mean {e.mean():.2f}, p99 {np.percentile(e, 99):.1f}, max {e.max():.1f}")
    assert e.mean() < 1.0 and np.percentile(e, 99) < 3.0
