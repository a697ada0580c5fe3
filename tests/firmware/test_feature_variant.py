"""Adding observation inputs is a config entry, not a hand edit: a variant with the echo-memory
inputs goes env → export → host C kernel → AVR build → firmware in the loop, bit-exact."""

import numpy as np
import torch
import yaml

from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.agents.firmware_agent import FirmwareAgent
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.ckernel import CKernel
from sonarfollow.export.export import build_c_export, export_c
from sonarfollow.export.quantize import forward_int
from tests.firmware.conftest import make_firmware
from tests.firmware.test_in_the_loop import _reference_pwm

VARIANT = {"observation": {"history": 2, "features": ["ranges", "since_echo", "prev_duty", "last_range"]},
           "episode": {"duration_s": 6.0}}


def test_a_variant_observation_end_to_end(harness, tmp_path):
    from stable_baselines3 import PPO

    env_yaml = tmp_path / "variant.yaml"
    env_yaml.write_text(yaml.safe_dump(VARIANT))
    cfg = load_env_config(env_yaml)
    env = SonarFollowEnv(cfg)
    assert env.observation_space.shape == (10,)
    model = PPO("MlpPolicy", env, seed=5, device="cpu", n_steps=64, batch_size=64,
                policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [16]}, "activation_fn": torch.nn.ReLU})
    model.save(tmp_path / "model.zip")
    meta = export_c(tmp_path / "model.zip", tmp_path / "export", str(env_yaml))
    assert meta["inputs"] == env.obs_spec.names
    q, _, _ = build_c_export(tmp_path / "model.zip", str(env_yaml))
    # host C kernel = the NumPy reference on the env's own observations
    obs = [env.reset(seed=1)[0]]
    for _ in range(200):
        obs.append(env.step(model.predict(obs[-1], deterministic=True)[0])[0])
    x = q.inputs.ints_from_obs(np.array(obs))
    np.testing.assert_array_equal(CKernel(q).run(x), forward_int(q, x))
    # the AVR build of the variant, in the loop: every command equals the reference
    elf = make_firmware(tmp_path / "fw", f"POLICY={tmp_path / 'export' / 'sf_policy_data.h'}")
    agent = FirmwareAgent(cfg, elf=elf)
    run_episode(agent, env, "leaving_cones", 2)
    agent.close()
    assert "selftest=ok" in agent.boot
    assert _reference_pwm(q, agent.telemetry) >= 90
