"""A model file cannot run code (issue 28): the actor is read from the weights alone, a full
model and VecNormalize statistics are unpickled only from harmless classes, a file that needs
more is refused in one line unless ``--trust-model``, and a damaged archive says so first.

Every hostile file here does something a test can see (it touches a marker file) where an
attacker's would do anything; the payloads keep the file working, as a real one would."""

import base64
import json
import pathlib
import pickle
import shutil
import subprocess
import zipfile

import cloudpickle
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sonarfollow.export import actor as A
from sonarfollow.export.actor import ModelError, actor_from_sb3_policy, load_actor, load_model
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from tests.test_cli_errors import shown_lines, sonarfollow

HINT = "pass --trust-model if you trust it"
TRUST_ENV = "SONARFOLLOW_TRUST_MODEL"
"""What ``--trust-model`` sets (cli.py), for the workers too."""


class _Touch:
    """Unpickled, it touches ``marker`` (an attacker's payload would do anything instead)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.marker),)


class _SpaceThatTouches:
    """Unpickles as the very observation space it wraps, having touched the marker on the way:
    a model that works, and runs code when it is loaded."""

    def __init__(self, space, marker):
        self.space, self.marker = space, marker

    def __reduce__(self):
        s = self.space
        return type(s), (s.low, s.high, s.shape, s.dtype), {**vars(s), "_payload": _Touch(self.marker)}


class _ForeignPolicy(ActorCriticPolicy):
    """An actor-critic policy of someone else's module: its code is the file's to name."""


def _rewrite(src, dst, **pickled) -> pathlib.Path:
    """A copy of the model zip ``src`` whose ``data`` holds ``pickled`` as SB3 writes what JSON
    cannot hold (a base64 cloudpickle)."""
    with zipfile.ZipFile(src) as zin:
        members = {i.filename: zin.read(i) for i in zin.infolist()}
    data = json.loads(members["data"])
    for key, obj in pickled.items():
        data[key] = {":type:": str(type(obj)), ":serialized:": base64.b64encode(cloudpickle.dumps(obj)).decode()}
    members["data"] = json.dumps(data, indent=4).encode()
    dst = pathlib.Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(dst, "w") as zout:
        for name, content in members.items():
            zout.writestr(name, content)
    return dst


def _no_unpickling(monkeypatch):
    """Any unpickling with pickle's own class lookup (SB3's cloudpickle.loads, pickle.load)
    fails the test."""
    def refuse(*_a, **_k):
        raise AssertionError("a model file was unpickled with pickle's own class lookup")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)


@pytest.fixture(scope="module")
def models(tmp_path_factory, sb3_model_path):
    """The shipped policy and fresh (untrained) models of every kind the project reads."""
    import torch.nn as nn

    from sonarfollow.agents.asymmetric import AsymmetricActorCriticPolicy, PrivilegedObservation
    from sonarfollow.training.train import load_train_config, ppo_kwargs

    d = tmp_path_factory.mktemp("kinds")
    out = {"shipped": A.DEFAULT_MODEL, "relu": sb3_model_path}
    PPO("MlpPolicy", SonarFollowEnv(), n_steps=64, batch_size=64, device="cpu", seed=0).save(d / "tanh.zip")
    A2C("MlpPolicy", SonarFollowEnv(), n_steps=8, device="cpu", seed=0).save(d / "a2c.zip")
    PPO(AsymmetricActorCriticPolicy, PrivilegedObservation(SonarFollowEnv()), n_steps=64, batch_size=64,
        device="cpu", seed=0, policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [32]}, "activation_fn": nn.ReLU,
                                             "n_actor_inputs": SonarFollowEnv().observation_space.shape[0]}
        ).save(d / "asymmetric.zip")
    # as agents/train.py builds its model: the config's kwargs, a linear learning-rate schedule
    p = load_train_config(overrides={"ppo": {"learning_rate_final": 1e-5, "n_steps": 64, "batch_size": 64}}).ppo
    PPO("MlpPolicy", SonarFollowEnv(), seed=0, device="cpu",
        policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [32]}, "activation_fn": nn.ReLU, "log_std_init": -1.0},
        **ppo_kwargs(p)).save(d / "train_like.zip")
    # behind VecNormalize, its statistics beside it
    (d / "vn").mkdir()
    venv = VecNormalize(DummyVecEnv([SonarFollowEnv]), norm_reward=False, clip_obs=1e3)
    n = venv.observation_space.shape[0]
    rng = np.random.default_rng(0)
    venv.obs_rms.mean, venv.obs_rms.var = rng.uniform(0.3, 0.7, n), rng.uniform(0.01, 0.2, n)
    PPO("MlpPolicy", venv, n_steps=64, batch_size=64, device="cpu", seed=1,
        policy_kwargs={"net_arch": [16, 16], "activation_fn": nn.ReLU}).save(d / "vn" / "model.zip")
    venv.save(str(d / "vn" / "vecnormalize.pkl"))
    for name in ("tanh", "a2c", "asymmetric", "train_like"):
        out[name] = d / f"{name}.zip"
    out["vecnormalize"] = d / "vn" / "model.zip"
    return out


def _sb3_load(path):
    """What the loader did before issue 28 (SB3's own load: it unpickles the file's settings)."""
    for algo in (PPO, A2C):
        try:
            return algo.load(path, device="cpu")
        except Exception:  # noqa: BLE001
            continue
    raise AssertionError(f"SB3 cannot load {path}")


def _sb3_actor(path):
    model = _sb3_load(path)
    norm = None
    if (path.parent / "vecnormalize.pkl").is_file():
        with open(path.parent / "vecnormalize.pkl", "rb") as fh:
            vn = pickle.load(fh)
        space = model.observation_space
        norm = A.ObsNorm(np.asarray(vn.obs_rms.mean, np.float64), np.asarray(vn.obs_rms.var, np.float64),
                         float(vn.epsilon), float(vn.clip_obs), np.asarray(space.low, np.float64),
                         np.asarray(space.high, np.float64))
    return actor_from_sb3_policy(model.policy, str(path), norm)


KINDS = ("shipped", "relu", "tanh", "a2c", "asymmetric", "train_like", "vecnormalize")


@pytest.mark.parametrize("kind", KINDS)
def test_the_weights_only_actor_is_sb3s_bit_for_bit(models, kind, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    want = _sb3_actor(models[kind])
    _no_unpickling(monkeypatch)
    got = load_actor(models[kind])
    assert got.activation == want.activation and got.sizes == want.sizes and got.digest() == want.digest()
    assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(got.weights, want.weights))
    assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(got.biases, want.biases))
    assert (got.obs_norm is None) == (want.obs_norm is None) == (kind != "vecnormalize")
    if kind == "vecnormalize":
        for field in ("mean", "var", "low", "high"):
            assert np.array_equal(getattr(got.obs_norm, field), getattr(want.obs_norm, field)), field
        assert (got.obs_norm.epsilon, got.obs_norm.clip) == (want.obs_norm.epsilon, want.obs_norm.clip)
    assert got.activation == {"tanh": "tanh", "a2c": "tanh"}.get(kind, "relu")


@pytest.mark.parametrize("kind", ("shipped", "tanh", "a2c", "asymmetric", "train_like"))
def test_the_full_model_loads_without_unpickling_and_is_sb3s(models, kind, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    want = _sb3_load(models[kind])
    _no_unpickling(monkeypatch)
    got = load_model(models[kind])
    assert type(got) is type(want) and type(got.policy) is type(want.policy)
    sd_got, sd_want = got.policy.state_dict(), want.policy.state_dict()
    assert sd_got.keys() == sd_want.keys() and all(torch.equal(sd_got[k], sd_want[k]) for k in sd_got)
    assert got.observation_space == want.observation_space and got.action_space == want.action_space
    assert got.policy_kwargs == want.policy_kwargs and got.num_timesteps == want.num_timesteps
    for progress in (1.0, 0.5, 0.0):
        assert got.lr_schedule(progress) == want.lr_schedule(progress)
        if hasattr(want, "clip_range"):
            assert got.clip_range(progress) == want.clip_range(progress)
    obs = np.random.default_rng(0).uniform(-1, 1, (16, want.observation_space.shape[0])).astype(np.float32)
    assert np.array_equal(got.predict(obs, deterministic=True)[0], want.predict(obs, deterministic=True)[0])


@pytest.fixture
def hostile(models, tmp_path):
    """A working model whose observation space touches a marker when unpickled."""
    marker = tmp_path / "pwned"
    space = PPO.load(models["relu"], device="cpu").observation_space
    path = _rewrite(models["relu"], tmp_path / "hostile" / "model.zip",
                    observation_space=_SpaceThatTouches(space, marker))
    return path, marker


def _short_env(tmp_path) -> str:
    p = tmp_path / "short.yaml"
    p.write_text("episode:\n  duration_s: 0.5\n")
    return str(p)


def _evaluate(model, tmp_path, *flags) -> subprocess.CompletedProcess:
    return sonarfollow("evaluate", "--agent", str(model), "--seeds", "1", "--workers", "1", "--env-config",
                       _short_env(tmp_path), "--out", str(tmp_path / "eval"), *flags, cwd=tmp_path)


@pytest.mark.slow
def test_a_payload_in_what_the_actor_reads_never_runs(hostile, tmp_path, monkeypatch):
    path, marker = hostile
    monkeypatch.delenv(TRUST_ENV, raising=False)
    want = f"{path}: loading it needs unpickling code from the file (observation_space: pathlib.Path.touch); {HINT}"
    for load in (load_actor, load_model):
        with pytest.raises(ModelError) as err:
            load(path)
        assert str(err.value) == want
        assert not marker.exists()
    res = _evaluate(path, tmp_path)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2 and lines == [f"sonarfollow evaluate: error: {want}"], res.stderr
    assert not marker.exists()


def test_a_payload_the_actor_does_not_read_is_never_touched(models, tmp_path, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    marker = tmp_path / "pwned"
    path = _rewrite(models["relu"], tmp_path / "model.zip", ep_info_buffer=_Touch(marker))
    assert load_actor(path).digest() == load_actor(models["relu"]).digest()  # the weights: nothing to trust
    with pytest.raises(ModelError, match=r"\(ep_info_buffer: pathlib\.Path\.touch\); pass --trust-model"):
        load_model(path)  # the whole model: it needs the payload
    assert not marker.exists()


@pytest.mark.slow
def test_trust_model_loads_as_sb3_does_running_the_files_code(hostile, models, tmp_path, monkeypatch):
    path, marker = hostile
    monkeypatch.delenv(TRUST_ENV, raising=False)
    model = load_model(path, trust=True)
    assert marker.exists() and model.observation_space.shape == (A.load_actor(models["relu"]).sizes[0],)
    marker.unlink()
    monkeypatch.setenv(TRUST_ENV, "1")
    assert load_actor(path).digest() == load_actor(models["relu"]).digest() and marker.exists()
    marker.unlink()
    monkeypatch.delenv(TRUST_ENV)
    res = _evaluate(path, tmp_path, "--trust-model")
    assert res.returncode == 0, res.stderr
    assert marker.exists()


def test_an_unknown_policy_class_is_code_to_trust(models, tmp_path, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    path = _rewrite(models["relu"], tmp_path / "model.zip", policy_class=_ForeignPolicy)
    name = f"{__name__}._ForeignPolicy"
    for load in (load_actor, load_model):
        with pytest.raises(ModelError) as err:
            load(path)
        assert str(err.value) == (f"{path}: loading it needs unpickling code from the file (policy_class: {name}); "
                                  f"{HINT}")
    assert isinstance(load_model(path, trust=True).policy, _ForeignPolicy)


def _hostile_vecnormalize(folder, marker, models):
    """A model beside real VecNormalize statistics that also touch a marker when unpickled."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(models["vecnormalize"], folder / "model.zip")
    with open(models["vecnormalize"].parent / "vecnormalize.pkl", "rb") as fh:
        vn = pickle.load(fh)
    vn.__dict__.update(class_attributes={}, returns=None, venv=None)  # what __getstate__ drops
    vn.__dict__["_payload"] = _Touch(marker)
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(vn))
    return folder / "model.zip"


@pytest.mark.slow
def test_a_vecnormalize_payload_never_runs(models, tmp_path, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    marker = tmp_path / "pwned"
    path = _hostile_vecnormalize(tmp_path / "run", marker, models)
    want = (f"{path.parent / 'vecnormalize.pkl'}: loading it needs unpickling code from the file "
            f"(pathlib.Path.touch); {HINT}")
    with pytest.raises(ModelError) as err:
        load_actor(path)
    assert str(err.value) == want and not marker.exists()
    res = _evaluate(path, tmp_path)
    assert res.returncode == 2 and shown_lines(res.stderr) == [f"sonarfollow evaluate: error: {want}"], res.stderr
    assert not marker.exists()
    # trusted: read as pickle reads it, the same statistics as the clean file's
    got, clean = load_actor(path, trust=True), load_actor(models["vecnormalize"])
    assert marker.exists()
    assert np.array_equal(got.obs_norm.mean, clean.obs_norm.mean)
    assert np.array_equal(got.obs_norm.var, clean.obs_norm.var)


def test_a_vecnormalize_pickle_of_anything_else_names_the_global(models, tmp_path, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    (tmp_path / "model.zip").write_bytes(models["relu"].read_bytes())
    (tmp_path / "vecnormalize.pkl").write_bytes(pickle.dumps(print))
    with pytest.raises(ModelError, match=r"vecnormalize\.pkl: loading it needs unpickling code from the file "
                                         r"\(builtins\.print\); pass --trust-model"):
        load_actor(tmp_path / "model.zip")


def _flip_a_byte_in(src, dst, member: str) -> pathlib.Path:
    raw = bytearray(pathlib.Path(src).read_bytes())
    with zipfile.ZipFile(src) as zf:
        info = zf.getinfo(member)
    # the member's data: after its local header (30 bytes, its name, its extra field)
    name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    raw[start + info.compress_size // 2] ^= 0x10
    pathlib.Path(dst).write_bytes(bytes(raw))
    return pathlib.Path(dst)


@pytest.mark.slow
def test_a_flipped_byte_is_a_corrupt_archive_before_anything_else(tmp_path):
    """Probe 7: a damaged policy.pth of the shipped (asymmetric) policy was reported as a policy of
    the wrong kind."""
    path = _flip_a_byte_in(A.DEFAULT_MODEL, tmp_path / "policy.zip", "policy.pth")
    want = f"{path}: corrupt archive: member policy.pth fails its CRC check"
    for load in (load_actor, load_model):
        with pytest.raises(ModelError) as err:
            load(path)
        assert str(err.value) == want
    res = _evaluate(path, tmp_path)
    assert res.returncode == 2 and shown_lines(res.stderr) == [f"sonarfollow evaluate: error: {want}"], res.stderr
    cut = tmp_path / "cut.zip"
    cut.write_bytes(A.DEFAULT_MODEL.read_bytes()[:-100])  # its central directory cut off
    with pytest.raises(ModelError, match=r"cut\.zip is not a readable PPO model: not a readable zip archive"):
        load_actor(cut)


def test_trust_comes_from_the_argument_or_the_environment(monkeypatch):
    assert A.TRUST_MODEL_ENV == TRUST_ENV
    monkeypatch.delenv(TRUST_ENV, raising=False)
    assert not A.model_trusted() and A.model_trusted(True)
    monkeypatch.setenv(TRUST_ENV, "1")
    assert A.model_trusted() and not A.model_trusted(False)


class _ObjectDtypeFlagsCleared:
    """NumPy's object dtype with its flags cleared by the pickle's BUILD: NumPy then builds an
    array of Python objects over the file's bytes (pointers: a crash, or worse)."""

    def __reduce__(self):
        return np.dtype, ("O8", False, True), (3, "|", None, None, None, -1, -1, 0)


class _FloatDtypeResized:
    def __reduce__(self):
        return np.dtype, ("f8", False, True), (3, "<", None, None, None, 64, 1, 0)


class _ObjectsOverBytes:
    def __init__(self, dtype):
        self.dtype = dtype

    def __reduce__(self):
        from numpy._core.numeric import _frombuffer

        return _frombuffer, (b"A" * 8, self.dtype, (1,), "C")


class _ArrayCalledOverBytes:
    def __reduce__(self):
        return np.ndarray, ((1,), "O", b"A" * 8)  # the dtype by name: no dtype object to check


@pytest.mark.parametrize("payload, refusal", [
    (_ObjectsOverBytes(_ObjectDtypeFlagsCleared()), "a numpy array of dtype('O')"),
    (_ObjectsOverBytes(_FloatDtypeResized()), "a numpy dtype state (3, '<', None, None, None, 64, 1, 0)"),
    (_ArrayCalledOverBytes(), "numpy.ndarray called"),
    (np.array([1, "x"], dtype=object), "a numpy array of dtype('O')"),
], ids=["object-dtype-flags-cleared", "float-dtype-resized", "ndarray-over-bytes", "object-array"])
@pytest.mark.slow
def test_numpy_arrays_are_of_numbers_only_so_no_pointer_comes_from_the_file(models, tmp_path, payload, refusal):
    """In a subprocess: were a check missing, NumPy would dereference the file's bytes and crash."""
    with open(models["vecnormalize"].parent / "vecnormalize.pkl", "rb") as fh:
        vn = pickle.load(fh)
    vn.__dict__.update(class_attributes={}, returns=None, venv=None)
    vn.obs_rms.mean = payload
    (tmp_path / "run").mkdir()
    shutil.copy(models["vecnormalize"], tmp_path / "run" / "model.zip")
    (tmp_path / "run" / "vecnormalize.pkl").write_bytes(pickle.dumps(vn))
    res = _evaluate(tmp_path / "run" / "model.zip", tmp_path)
    lines = shown_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1 and f"({refusal}" in lines[0] and HINT in lines[0], res.stderr
