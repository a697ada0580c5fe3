"""The env as Gymnasium's own tools use it: check_env with every declared render mode on a
machine without a display, RecordVideo (the ``video`` extra), strict reset options."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from sonarfollow.envs import ENV_ID
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv

CHECK = """
import warnings
import gymnasium as gym
import sonarfollow
from gymnasium.utils.env_checker import check_env
env = gym.make("SonarFollow-v0").unwrapped
assert "human" in env.metadata["render_modes"]
check_env(env)  # builds the env in every declared render mode, "human" included
print("ok")
"""


@pytest.mark.slow
def test_gymnasium_check_env_with_render_modes_and_no_display():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MPLBACKEND"] = "Agg"
    res = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr
    assert "no display" in res.stderr  # said once, as a warning, not an error


@pytest.mark.slow
def test_record_video_writes_a_video(tmp_path):
    pytest.importorskip("moviepy", reason="the video extra: pip install 'sonarfollow[video]'")
    from gymnasium.wrappers import RecordVideo

    env = gym.make(ENV_ID, render_mode="rgb_array", config=load_env_config(overrides={"episode": {"duration_s": 0.6}}))
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda k: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.array([0.5, 0.5]))
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_reset_options_are_strict():
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"scenarios": ["cruise", "s_curve"]}}))
    env.reset(seed=0, options={"scenario": "s_curve"})
    assert env.reset(seed=0, options=None)[1]["scenario"] in ("cruise", "s_curve")
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['scenaro'\]; allowed: \['scenario'\]"):
        env.reset(seed=0, options={"scenaro": "cruise"})
    with pytest.raises(ValueError, match="scenario 'sharp_turn' not in episode.scenarios"):
        env.reset(seed=0, options={"scenario": "sharp_turn"})
