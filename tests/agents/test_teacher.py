"""The privileged teacher (agents/teacher.py): it starts as its initial policy, reads the truth
through the evaluation suite, cannot be exported, and its student is seeded."""

import numpy as np
import pytest

from sonarfollow.training import teacher as T
from sonarfollow.agents.asymmetric import PRIVILEGED
from sonarfollow.agents.registry import make_agent
from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.agents.ppo import PolicyAgent, PrivilegedPolicyAgent
from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.actor import DEFAULT_MODEL, ModelError, actor_from_sb3_policy, load_actor, load_model

pytestmark = pytest.mark.torch_numerics  # run again by `make test` under another numeric configuration

# one PPO rollout of 2 envs, 2-s episodes
TINY = {"n_envs": 2, "ppo": {"n_steps": 256, "batch_size": 128, "n_epochs": 1},
        "env_overrides": {"episode": {"duration_s": 2.0}}}
N_OBS = 12


@pytest.fixture(scope="module")
def teacher_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "teacher.zip"
    T.fine_tune(None, 0, 512, out, privileged_actor=True, overrides=TINY)
    return out


def test_a_widened_teacher_acts_as_its_initial_policy(rng):
    from stable_baselines3 import PPO
    import torch

    from sonarfollow.agents.asymmetric import AsymmetricActorCriticPolicy
    from sonarfollow.training.vec_env import make_batched

    base = load_model(DEFAULT_MODEL)
    venv = make_batched(1, config=load_env_config(), privileged=True)
    kw = {"net_arch": {"pi": [16, 16], "vf": [64, 64]}, "activation_fn": torch.nn.ReLU,
          "n_actor_inputs": N_OBS + len(PRIVILEGED)}
    model = PPO(AsymmetricActorCriticPolicy, venv, seed=0, device="cpu", policy_kwargs=kw)
    T.widen(base.policy, model.policy)
    wide, narrow = actor_from_sb3_policy(model.policy), actor_from_sb3_policy(base.policy)
    assert wide.sizes[0] == N_OBS + len(PRIVILEGED) and narrow.sizes[0] == N_OBS
    # the weights, exactly (a copy, no arithmetic): the robot's columns as they were, the
    # privileged ones zero, every other tensor (the actor's later layers, the critic) the same
    first = "mlp_extractor.policy_net.0.weight"
    wide_sd, narrow_sd = model.policy.state_dict(), base.policy.state_dict()
    assert torch.equal(wide_sd[first][:, :N_OBS], narrow_sd[first]) and not wide_sd[first][:, N_OBS:].any()
    for k, v in wide_sd.items():
        assert k == first or torch.equal(v, narrow_sd[k]), k
    # the outputs within float tolerance: a wider product sums in another order (BLAS blocking,
    # SIMD width and thread count differ between CPUs), so its last bits may differ
    x = rng.uniform(-1, 1, (64, N_OBS + len(PRIVILEGED))).astype(np.float32)
    np.testing.assert_allclose(wide.act(x), narrow.act(x[:, :N_OBS]), rtol=1e-5, atol=1e-6)
    obs = torch.as_tensor(x)
    torch.testing.assert_close(model.policy.predict_values(obs), base.policy.predict_values(obs), rtol=1e-5, atol=1e-6)

    other = PPO(AsymmetricActorCriticPolicy, venv, seed=0, device="cpu",
                policy_kwargs={**kw, "net_arch": {"pi": [8, 8], "vf": [64, 64]}})
    with pytest.raises(ModelError, match="layers differ"):
        T.widen(base.policy, other.policy)
    narrow_too = PPO(AsymmetricActorCriticPolicy, venv, seed=0, device="cpu", policy_kwargs={**kw, "n_actor_inputs": N_OBS})
    with pytest.raises(ModelError, match="cannot be widened"):
        T.widen(base.policy, narrow_too.policy)
    venv.close()


def test_the_teacher_reads_in_the_suite_what_it_read_in_training(teacher_zip):
    """The input the evaluation agent builds from (obs, info) equals the training envs'
    privileged observation, value for value, along one episode."""
    from sonarfollow.training.vec_env import BatchedVecEnv

    env_cfg = load_env_config()
    agent = make_agent(str(teacher_zip), env_cfg)
    seen = []
    agent.actor = type("Recorder", (), {"act": lambda self, x: seen.append(x) or np.array([0.3, 0.5], np.float32)})()
    venv = BatchedVecEnv(1, config=env_cfg, privileged=True)
    venv.seed(77)
    trained = [venv.reset()[0]]
    env = SonarFollowEnv(env_cfg)
    obs, info = env.reset(seed=77)
    agent.reset()
    for _ in range(40):
        agent.observe(info)
        action = agent.act(obs)
        obs, _, _, _, info = env.step(action)
        o, _, done, _ = venv.step(action[None])
        assert not done[0]
        trained.append(o[0])
    agent.observe(info)
    agent.act(obs)
    assert len(seen) == len(trained) and all(np.array_equal(a, b) for a, b in zip(seen, trained))
    venv.close()


def test_the_teacher_reads_the_truth_in_the_suite_and_is_refused_by_the_export(teacher_zip):
    env_cfg = load_env_config()
    agent = make_agent(str(teacher_zip), env_cfg)
    assert isinstance(agent, PrivilegedPolicyAgent) and agent.extra_inputs == len(PRIVILEGED)
    with pytest.raises(RuntimeError, match="observe"):
        agent.act(np.zeros(N_OBS, np.float32))
    ep = run_episode(agent, SonarFollowEnv(env_cfg), "cruise", 2_000_000)
    assert ep.steps > 0 and ep.echoed > 0
    # the robot's policies stay plain agents
    assert type(make_agent("ppo", env_cfg)) is PolicyAgent

    from sonarfollow.contract import ObservationSpec
    from sonarfollow.export.quantize import quantize

    with pytest.raises(ModelError, match=f"takes {N_OBS + len(PRIVILEGED)} inputs"):
        quantize(load_actor(teacher_zip), ObservationSpec.from_env(env_cfg), np.zeros((4, N_OBS), np.float32))


def test_the_control_keeps_the_robots_inputs(tmp_path):
    out = tmp_path / "control.zip"
    T.fine_tune(None, 0, 512, out, privileged_actor=False, overrides=TINY)
    assert load_actor(out).sizes[0] == N_OBS
    with pytest.raises(ModelError, match="its actor reads 12 values"):
        T.fine_tune(None, 0, 512, tmp_path / "other.zip", privileged_actor=False,
                    overrides={**TINY, "env_overrides": {**TINY["env_overrides"], "observation": {"history": 2}}})
    assert not (tmp_path / "other.zip").exists()


def test_the_student_is_seeded_and_takes_the_robots_inputs(teacher_zip, tmp_path):
    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    la = T.distill(teacher_zip, None, 3, 1, 1, a, overrides=TINY)
    lb = T.distill(teacher_zip, None, 3, 1, 1, b, overrides=TINY)
    assert len(la) == 2 and la == lb
    wa, wb = load_actor(a), load_actor(b)
    assert wa.sizes[0] == N_OBS
    assert all(np.array_equal(x, y) for x, y in zip(wa.weights, wb.weights))
    # and it learnt from the teacher: not the initial policy any more
    assert not all(np.array_equal(x, y) for x, y in zip(wa.weights, load_actor(DEFAULT_MODEL).weights))


def test_bad_input_is_refused_by_name(tmp_path):
    with pytest.raises(ModelError, match="is not a privileged teacher"):
        T.distill(DEFAULT_MODEL, None, 0, 0, 1, tmp_path / "s.zip", overrides=TINY)
    with pytest.raises(ConfigError, match="distinct"):
        T.run(None, [0, 0], 512, 0, 1, tmp_path / "out")
    with pytest.raises(ConfigError, match="DAgger rounds must be in 0..20"):
        T.run(None, [0], 512, 21, 1, tmp_path / "out")
    with pytest.raises(ConfigError, match="seeds must be an integer in 1..100"):
        T.run(None, [0], 512, 0, 1, tmp_path / "out", eval_seeds=101)
    with pytest.raises(ConfigError, match="seed"):  # the last seed's config is refused before the first trains
        T.run(None, [0, 400], 512, 0, 1, tmp_path / "out")
    from stable_baselines3 import PPO

    plain = tmp_path / "plain.zip"
    PPO("MlpPolicy", SonarFollowEnv(load_env_config()), n_steps=64, batch_size=64, device="cpu").save(plain)
    with pytest.raises(ModelError, match="asymmetric"):
        T.run(plain, [0], 512, 0, 1, tmp_path / "out")
    assert not (tmp_path / "out").exists()
