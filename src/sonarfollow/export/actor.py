"""The actor of a trained policy as plain NumPy: Linear layers with ReLU or tanh between them.

The float evaluation takes any such actor (any width and depth, ReLU or tanh, as RL Zoo's
default 64×64 tanh), optionally behind VecNormalize's observation statistics. The export is
narrower, and this is its contract with training: at most ``MAX_HIDDEN_LAYERS`` hidden layers of
at most ``MAX_WIDTH`` units, ReLU activations, a linear output clipped to [−1, 1] duty, and the
observation statistics folded into the first layer (:func:`fold_normalisation`). Both the float
evaluation and the int8 quantiser start from an :class:`ActorMLP`.
"""

from __future__ import annotations

import hashlib
import importlib
import io
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAX_HIDDEN_LAYERS = 2
MAX_WIDTH = 32
SUPPORTED_ACTIVATIONS = ("relu",)
"""What the int8 kernel computes; the float evaluation also takes ``FLOAT_ACTIVATIONS``."""
FLOAT_ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}
VECNORMALIZE_FILE = "vecnormalize.pkl"


class ModelError(ValueError):
    """A model file is missing, corrupt, or of an architecture the export does not support."""


@dataclass
class ActorMLP:
    weights: list[np.ndarray]
    """Per layer, shape (out, in), float32."""
    biases: list[np.ndarray]
    activation: str = "relu"
    source: str = ""
    obs_norm: "ObsNorm | None" = None
    """VecNormalize's observation statistics the policy was trained behind, if any."""

    def __post_init__(self):
        check_structure(self)

    @property
    def sizes(self) -> list[int]:
        return [self.weights[0].shape[1]] + [w.shape[0] for w in self.weights]

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """Raw (unclipped) actor output for a batch (N, in) or one observation (in,)."""
        x = np.asarray(obs, dtype=np.float32)
        if self.obs_norm is not None:
            x = self.obs_norm.apply(x)
        if x.shape[-1] != self.sizes[0]:
            raise ModelError(f"the actor takes {self.sizes[0]} observation values, got {x.shape[-1]}")
        act = FLOAT_ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w.T + b
            if i < len(self.weights) - 1:
                x = act(x)
        return x

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.forward(obs), -1.0, 1.0)

    def perturbed(self, rel: float, seed: int) -> "ActorMLP":
        """A copy with every weight and bias multiplied by ``1 + rel·N(0, 1)`` (seeded): at
        ``rel`` = 1e-3 far below one int8 step (~1/127 of a row's largest weight), to measure how
        much the closed loop moves for a change that is not quantisation's
        (agents/int8_check.py)."""
        if not (isinstance(rel, (int, float)) and 0 <= rel < 1):
            raise ValueError(f"a relative perturbation is in [0, 1), got {rel!r}")
        rng = np.random.default_rng(seed)
        scale = lambda a: (a * (1.0 + rel * rng.standard_normal(a.shape))).astype(np.float32)  # noqa: E731
        ws = [scale(w) for w in self.weights]
        return ActorMLP(ws, [scale(b) for b in self.biases], self.activation, self.source, self.obs_norm)

    def digest(self) -> str:
        h = hashlib.sha256()
        for w, b in zip(self.weights, self.biases):
            h.update(np.ascontiguousarray(w, np.float32).tobytes())
            h.update(np.ascontiguousarray(b, np.float32).tobytes())
        return h.hexdigest()


@dataclass
class ObsNorm:
    """VecNormalize's observation normalisation: clip((obs − mean) / sqrt(var + ε), ±clip)."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip: float
    low: np.ndarray
    high: np.ndarray
    """The observation space's bounds (from the model), where folding is exact or not."""

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var + self.epsilon)

    def apply(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)


def check_structure(actor: ActorMLP) -> None:
    """What any actor must be for the float evaluation: chained finite layers, 2 outputs."""
    if actor.activation not in FLOAT_ACTIVATIONS:
        raise ModelError(f"activation {actor.activation!r} is not supported (supported: {', '.join(FLOAT_ACTIVATIONS)})")
    if not actor.weights or len(actor.weights) != len(actor.biases):
        raise ModelError("the actor needs as many biases as weight matrices, at least one layer")
    prev = actor.weights[0].shape[1] if actor.weights[0].ndim == 2 else -1
    for i, (w, b) in enumerate(zip(actor.weights, actor.biases)):
        if w.ndim != 2 or w.shape[1] != prev or b.shape != (w.shape[0],):
            raise ModelError(f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from width {prev}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ModelError(f"layer {i} holds non-finite weights")
        prev = w.shape[0]
    if prev != 2:
        raise ModelError(f"the actor outputs {prev} values; the robot takes 2 (left, right duty)")
    if actor.obs_norm is not None and actor.obs_norm.mean.shape != (actor.sizes[0],):
        raise ModelError(f"VecNormalize statistics of shape {actor.obs_norm.mean.shape} do not fit the actor's "
                         f"{actor.sizes[0]} inputs")


def check_architecture(actor: ActorMLP) -> None:
    """What the int8 kernel can run (the float evaluation needs only :func:`check_structure`)."""
    check_structure(actor)
    if actor.activation not in SUPPORTED_ACTIVATIONS:
        raise ModelError(f"activation {actor.activation!r} is not supported by the int8 kernel "
                         f"(supported: {', '.join(SUPPORTED_ACTIVATIONS)}; the float evaluation takes it)")
    if actor.obs_norm is not None:
        raise ModelError("VecNormalize statistics must be folded into the first layer before export "
                         "(fold_normalisation)")
    n_hidden = len(actor.weights) - 1
    if not 0 <= n_hidden <= MAX_HIDDEN_LAYERS:
        raise ModelError(f"the actor has {n_hidden} hidden layers; at most {MAX_HIDDEN_LAYERS} are supported")
    for i, w in enumerate(actor.weights[:-1]):
        if w.shape[0] > MAX_WIDTH:
            raise ModelError(f"hidden layer {i} has {w.shape[0]} units; at most {MAX_WIDTH} are supported")


def fold_normalisation(actor: ActorMLP) -> ActorMLP:
    """The same actor with VecNormalize's affine map folded into the first layer:
    W' = W / std, b' = b − W' · mean. Exact only where the clip never binds, so refused unless
    the whole observation space normalises inside ±clip."""
    n = actor.obs_norm
    if n is None:
        return actor
    lo, hi = (n.low - n.mean) / n.std, (n.high - n.mean) / n.std
    worst = float(np.max(np.abs(np.concatenate([lo, hi]))))
    if not np.isfinite(worst) or worst > n.clip:
        raise ModelError(f"VecNormalize clips observations at ±{n.clip:g} inside the observation space "
                         f"(it reaches ±{worst:.3g}), which a first layer cannot fold; retrain with "
                         f"clip_obs ≥ {worst:.3g} or without norm_obs")
    w0 = (actor.weights[0] / n.std[None, :]).astype(np.float32)
    b0 = (actor.biases[0] - w0.astype(np.float64) @ n.mean).astype(np.float32)
    return ActorMLP([w0, *actor.weights[1:]], [b0, *actor.biases[1:]], actor.activation, actor.source)


def actor_from_sb3_policy(policy, source: str = "", obs_norm: ObsNorm | None = None) -> ActorMLP:
    """Extract the deterministic actor (mean of the Gaussian) from an SB3 ActorCriticPolicy."""
    import torch.nn as nn

    if not hasattr(policy, "mlp_extractor") or not hasattr(policy, "action_net"):
        raise ModelError(f"{type(policy).__name__} is not an actor-critic MLP policy (PPO or A2C with MlpPolicy)")
    layers = [m for m in policy.mlp_extractor.policy_net] + [policy.action_net]
    weights, biases, act = [], [], None
    names = {nn.ReLU: "relu", nn.Tanh: "tanh"}
    for m in layers:
        if isinstance(m, nn.Linear):
            weights.append(m.weight.detach().cpu().numpy().astype(np.float32))
            biases.append(m.bias.detach().cpu().numpy().astype(np.float32))
        elif type(m) in names:
            if act not in (None, names[type(m)]):
                raise ModelError("an actor mixing activations is not supported")
            act = names[type(m)]
        else:
            raise ModelError(f"layer {type(m).__name__} is not supported (Linear with ReLU or Tanh only)")
    if len(weights) > 1 and act is None:
        raise ModelError("hidden layers without an activation are not supported")
    return ActorMLP(weights, biases, act or "relu", source, obs_norm)


# -- reading model files without running code from them ------------------------------------------
# An SB3 ``.zip`` holds its weights as ``.pth`` files (read by torch's weights-only unpickler) and
# its settings as JSON, where whatever JSON cannot hold (the policy class, the spaces, the
# schedules, ...) is a base64 cloudpickle: unpickling that runs whatever code the file names. So
# nothing here unpickles with ``pickle``'s own class lookup: a restricted unpickler
# (:class:`_SafeUnpickler`) builds only the objects of :data:`SAFE_GLOBALS`, harmless whatever
# their arguments, and a file that needs anything else is refused unless trusted (``--trust-model``
# or :data:`TRUST_MODEL_ENV`), when it loads as SB3 loads it.

TRUST_MODEL_ENV = "SONARFOLLOW_TRUST_MODEL"
"""Set to 1 (the CLI's ``--trust-model`` sets it, for the workers too): a model file or
VecNormalize pickle that needs unpickling code of its own is loaded as SB3 loads it, running
that code."""

TRUST_HINT = "pass --trust-model if you trust it"

ACTOR_CRITIC_POLICIES = frozenset({
    "stable_baselines3.common.policies.ActorCriticPolicy",  # MlpPolicy of PPO and A2C
    "sonarfollow.agents.asymmetric.AsymmetricActorCriticPolicy",  # policy.asymmetric: true
})
"""The policy classes whose actor is ``mlp_extractor.policy_net`` (Linear and activation layers)
then ``action_net`` over the observation (the asymmetric one: over its first
``n_actor_inputs`` values, the first layer's width): what :func:`load_actor` reads from the
weights alone. Named, never imported, by the weights-only reader (export imports no agents);
:func:`load_model` imports them by name, as SB3's unpickling would."""

SAFE_GLOBALS = frozenset({
    # NumPy arrays, scalars and dtypes of numbers (a NumPy 1 pickle's numpy.core.*: the same; all
    # resolved to checked stand-ins, _SUBSTITUTES)
    "numpy.dtype", "numpy.ndarray", "numpy._core.multiarray._reconstruct", "numpy._core.multiarray.scalar",
    "numpy._core.numeric._frombuffer", "_codecs.encode",
    # a space's seeded generator
    "numpy.random._pickle.__generator_ctor", "numpy.random._pickle.__bit_generator_ctor",
    "numpy.random._pickle.__randomstate_ctor", "numpy.random._pcg64.PCG64", "numpy.random._pcg64.PCG64DXSM",
    "numpy.random._mt19937.MT19937", "numpy.random._philox.Philox", "numpy.random._sfc64.SFC64",
    "numpy.random.bit_generator.SeedSequence", "numpy.random.bit_generator.__pyx_unpickle_SeedSequence",
    # plain containers (the episode-info buffers are deques)
    "builtins.set", "builtins.frozenset", "builtins.bytes", "builtins.complex", "builtins.slice", "builtins.bytearray",
    "collections.deque", "collections.OrderedDict",
    # Gymnasium's spaces
    "gymnasium.spaces.box.Box", "gymnasium.spaces.discrete.Discrete", "gymnasium.spaces.multi_discrete.MultiDiscrete",
    "gymnasium.spaces.multi_binary.MultiBinary", "gymnasium.spaces.dict.Dict", "gymnasium.spaces.tuple.Tuple",
    # SB3's schedules, rollout buffers, flat features and VecNormalize statistics
    "stable_baselines3.common.utils.FloatSchedule", "stable_baselines3.common.utils.ConstantSchedule",
    "stable_baselines3.common.utils.LinearSchedule", "stable_baselines3.common.buffers.RolloutBuffer",
    "stable_baselines3.common.buffers.DictRolloutBuffer", "stable_baselines3.common.torch_layers.FlattenExtractor",
    "stable_baselines3.common.running_mean_std.RunningMeanStd",
    "stable_baselines3.common.vec_env.vec_normalize.VecNormalize",
    # policy_kwargs: activations and optimisers
    *(f"torch.nn.modules.activation.{n}" for n in ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid",
                                                    "Softplus", "Mish")),
    "torch.optim.adam.Adam", "torch.optim.adamw.AdamW", "torch.optim.rmsprop.RMSprop", "torch.optim.sgd.SGD",
    *ACTOR_CRITIC_POLICIES,
})
"""What a model's settings or a VecNormalize pickle may be built from without trust: data types
and classes that only store values, whatever arguments the file calls them with. No function
that reaches files, modules, code or attributes by name (``eval``, ``getattr``, ``os.system``,
``Path.touch``, ...)."""

_RECOMPUTED_ON_LOAD = {"lr_schedule": "learning_rate"}
"""Settings SB3's ``_setup_model`` rebuilds from another one (``FloatSchedule(learning_rate)``):
a file's own copy is not needed when the other loads safely."""


def model_trusted(trust: bool | None = None) -> bool:
    """``trust`` if given, else whether :data:`TRUST_MODEL_ENV` is set (to 1)."""
    if trust is not None:
        return bool(trust)
    return os.environ.get(TRUST_MODEL_ENV, "").strip().lower() in ("1", "true", "yes", "on")


class _NeedsCode(Exception):
    """Building a pickled value needs something outside :data:`SAFE_GLOBALS` (``what``)."""

    def __init__(self, what: str, key: str | None = None):
        super().__init__(what)
        self.what, self.key = what, key

    def detail(self) -> str:
        return f"{self.key}: {self.what}" if self.key else self.what


def _trust_message(path: Path, needs: list[_NeedsCode]) -> str:
    what = ", ".join(n.detail() for n in needs)
    return f"{path}: loading it needs unpickling code from the file ({what}); {TRUST_HINT}"


class _PolicyName(str):
    """An allowed policy class, by name only (the weights-only reader imports no policy code)."""


def _encode_text(text: str, encoding: str = "utf-8") -> bytes:
    """``_codecs.encode`` as a protocol-2 pickle calls it for bytes (latin-1), no other codec."""
    if not isinstance(text, str) or str(encoding).lower().replace("_", "-") not in ("latin1", "latin-1", "utf-8",
                                                                                     "utf8", "ascii"):
        raise _NeedsCode(f"_codecs.encode with {encoding!r}")
    return text.encode(encoding)


# NumPy's own pickle helpers can build an array of Python objects over raw bytes (an object dtype
# given a buffer, or a dtype whose flags a BUILD cleared): pointers from the file, a crash or worse.
# So only arrays of numbers are built, through these checks around NumPy's helpers.
_NUMERIC_KINDS = "biufc"


class _NdarrayType:
    """``numpy.ndarray`` as a pickle names it: only the type ``_reconstruct`` is to build, never
    called (its constructor takes a buffer and a dtype)."""

    def __repr__(self) -> str:
        return "numpy.ndarray"

    def __call__(self, *args, **kwargs):
        raise _NeedsCode("numpy.ndarray called (an array over raw bytes)")


_NDARRAY = _NdarrayType()


def _numeric_dtype(dtype) -> np.dtype:
    if not (isinstance(dtype, np.dtype) and dtype.kind in _NUMERIC_KINDS and dtype.fields is None
            and dtype.subdtype is None):
        raise _NeedsCode(f"a numpy array of {dtype!r} (only bool, integer, float and complex load without trust)")
    return dtype


def _numpy_core(module: str, name: str):
    """``numpy._core.<module>.<name>`` (``numpy.core`` in NumPy 1)."""
    try:
        return getattr(importlib.import_module(f"numpy._core.{module}"), name)
    except (ImportError, AttributeError):
        return getattr(importlib.import_module(f"numpy.core.{module}"), name)


def _np_dtype(spec, align=False, copy=False) -> np.dtype:
    if not isinstance(spec, str):
        raise _NeedsCode(f"numpy.dtype of a {type(spec).__name__}")
    return _numeric_dtype(np.dtype(spec, bool(align), bool(copy)))


def _np_reconstruct(subtype, shape, typecode=b"b"):
    if subtype is not _NDARRAY or not (isinstance(shape, tuple) and all(type(n) is int for n in shape)):
        raise _NeedsCode(f"numpy's _reconstruct of {subtype!r}")
    return _numpy_core("multiarray", "_reconstruct")(np.ndarray, shape, b"b")  # its dtype: the BUILD's, checked


def _np_frombuffer(buf, dtype, shape, order, *axis_order):
    _numeric_dtype(dtype)
    if not isinstance(buf, (bytes, bytearray)):
        raise _NeedsCode(f"a numpy array over a {type(buf).__name__}")
    return _numpy_core("numeric", "_frombuffer")(buf, dtype, shape, order, *axis_order)


def _np_scalar(dtype, *data):
    _numeric_dtype(dtype)
    if not all(isinstance(d, bytes) for d in data):
        raise _NeedsCode("a numpy scalar not from bytes")
    return _numpy_core("multiarray", "scalar")(dtype, *data)


def _dtype_with_state(dtype: np.dtype, state) -> np.dtype:
    """A BUILD of a numeric dtype: its byte order, nothing else (not its flags, size or fields)."""
    plain = (isinstance(state, tuple) and len(state) in (8, 9) and state[0] in (3, 4)
             and state[1] in ("<", ">", "|", "=") and state[2:5] == (None, None, None) and state[5:7] == (-1, -1)
             and state[7] == dtype.flags and (len(state) == 8 or state[8] is None))
    if not plain:
        raise _NeedsCode(f"a numpy dtype state {state!r:.80}")
    return dtype.newbyteorder(state[1]) if state[1] in "<>" else dtype


_SUBSTITUTES = {
    "numpy.dtype": _np_dtype, "numpy.ndarray": _NDARRAY, "numpy._core.multiarray._reconstruct": _np_reconstruct,
    "numpy._core.multiarray.scalar": _np_scalar, "numpy._core.numeric._frombuffer": _np_frombuffer,
    "_codecs.encode": _encode_text,
}
"""Globals resolved to a checked stand-in rather than the real one."""


def _resolve_global(module: str, name: str, policies_by_name: bool):
    if module.startswith("numpy.core."):  # NumPy 1's name of numpy._core
        module = "numpy._core." + module[len("numpy.core."):]
    full = f"{module}.{name}"
    if full in _SUBSTITUTES:
        return _SUBSTITUTES[full]
    if full not in SAFE_GLOBALS:
        raise _NeedsCode(full)
    if policies_by_name and full in ACTOR_CRITIC_POLICIES:
        return _PolicyName(full)
    return getattr(importlib.import_module(module), name)


class _SafeUnpickler(pickle._Unpickler):  # the Python one: its BUILD can be checked too
    """Unpickles only what :data:`SAFE_GLOBALS` names (every call a pickle makes goes to a
    global it looked up, here, or to a method of what those built), never sets the state of a
    class, and builds NumPy arrays of numbers only (:func:`_np_dtype` and its neighbours)."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, file, policies_by_name: bool = False):
        super().__init__(file)
        self._policies_by_name = policies_by_name

    def find_class(self, module, name):
        if self.proto < 3 and self.fix_imports:  # Python 2's names, as pickle maps them
            import _compat_pickle

            if (module, name) in _compat_pickle.NAME_MAPPING:
                module, name = _compat_pickle.NAME_MAPPING[(module, name)]
            elif module in _compat_pickle.IMPORT_MAPPING:
                module = _compat_pickle.IMPORT_MAPPING[module]
        return _resolve_global(module, name, self._policies_by_name)

    def _load_build(self):
        target = self.stack[-2]
        if isinstance(target, type):
            raise _NeedsCode(f"state set on the class {target.__module__}.{target.__qualname__}")
        if isinstance(target, np.dtype):
            built = _dtype_with_state(target, self.stack.pop())
            if built is not target:  # the memo too, where later references find it
                self.stack[-1] = built
                self.memo.update({k: built for k, v in self.memo.items() if v is target})
            return
        pickle._Unpickler.load_build(self)

    dispatch[pickle.BUILD[0]] = _load_build


def _safe_loads(payload: bytes, policies_by_name: bool = False):
    return _SafeUnpickler(io.BytesIO(payload), policies_by_name).load()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _read_archive(path: Path, raw: bytes, keep: tuple[str, ...] | None = None) -> dict[str, bytes]:
    """Every member of a zip read (so checked against its CRC) before anything is taken from
    it; the contents of ``keep`` (all, if None)."""
    import zipfile
    import zlib

    try:
        zf = zipfile.ZipFile(io.BytesIO(raw))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ModelError(f"{path} is not a readable PPO model: not a readable zip archive ({exc})") from None
    members = {}
    with zf:
        if zf.infolist() and min(i.header_offset for i in zf.infolist()) != 0:
            # a truncated model zip, whose end is a .pth's own (uncompressed) zip inside it
            raise ModelError(f"{path} is not a readable PPO model: not a readable zip archive (the archive found "
                             f"does not start at the file's start: a truncated or concatenated file)")
        for info in zf.infolist():
            try:
                with zf.open(info) as fh:
                    chunks = []
                    while chunk := fh.read(1 << 20):
                        if keep is None or info.filename in keep:
                            chunks.append(chunk)
            except zipfile.BadZipFile as exc:
                if "CRC" in str(exc):
                    raise ModelError(f"{path}: corrupt archive: member {info.filename} fails its CRC check") from None
                raise ModelError(f"{path}: corrupt archive: member {info.filename} is unreadable ({exc})") from None
            except (zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError) as exc:
                raise ModelError(f"{path}: corrupt archive: member {info.filename} is unreadable "
                                 f"({_one_line(exc)})") from None
            if keep is None or info.filename in keep:
                members[info.filename] = b"".join(chunks)
    return members


def _read_data(path: Path, members: dict[str, bytes]) -> dict:
    """The settings SB3 saved (its ``data`` member), as JSON: nothing unpickled."""
    import json

    if "data" not in members:
        raise ModelError(f"{path} is not a readable PPO model (no 'data' in the archive: not a Stable-Baselines3 "
                         f"model)")
    try:
        data = json.loads(members["data"])
    except (ValueError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path} is not a readable PPO model (its data is not JSON: {_one_line(exc)})") from None
    if not isinstance(data, dict):
        raise ModelError(f"{path} is not a readable PPO model (its data is not a JSON object)")
    return data


def _is_pickled(item) -> bool:
    return isinstance(item, dict) and ":serialized:" in item


def _safe_value(path: Path, data: dict, key: str, default=None, policies_by_name: bool = False):
    """``data[key]``, unpickled by :class:`_SafeUnpickler` if SB3 pickled it; ``_NeedsCode``
    (naming ``key``) if that needs more, a ModelError if it is not a pickle at all."""
    import base64
    import binascii

    item = data.get(key, default)
    if not _is_pickled(item):
        return item
    try:
        payload = base64.b64decode(str(item[":serialized:"]).encode(), validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ModelError(f"{path} is not a readable PPO model ({key}: {_one_line(exc)})") from None
    try:
        return _safe_loads(payload, policies_by_name)
    except _NeedsCode as need:
        raise _NeedsCode(need.what, key) from None
    except Exception as exc:  # noqa: BLE001 — a damaged or hostile pickle: unpickling, type and value errors alike
        raise _NeedsCode(f"unreadable pickle, {_one_line(exc)}", key) from None


def _refuse_foreign_sb3_policy(path: Path, need: _NeedsCode) -> None:
    """A policy class of SB3's own that is not an actor-critic MLP (SAC, TD3, DQN, CNN, ...):
    nothing to trust, a model that cannot drive the robot."""
    if need.key == "policy_class" and need.what.startswith("stable_baselines3."):
        module, _, name = need.what.rpartition(".")
        raise ModelError(f"{path} holds a policy from {module} ({name}); only PPO or A2C actor-critic policies "
                         f"(MlpPolicy) can drive the robot")


def _safe_objects(path: Path, data: dict) -> tuple[dict, list[_NeedsCode]]:
    """A safely built value for every pickled setting (SB3's ``custom_objects``: SB3 then
    unpickles none), and the settings that need more."""
    objects, needs = {}, []
    for key, item in data.items():
        if not _is_pickled(item):
            continue
        try:
            objects[key] = _safe_value(path, data, key)
        except _NeedsCode as need:
            needs.append(need)
    needs_keys = {n.key for n in needs}
    for key, source in _RECOMPUTED_ON_LOAD.items():
        if key in needs_keys and source in data and source not in needs_keys:
            objects[key] = None
            needs = [n for n in needs if n.key != key]
    return objects, needs


def load_obs_norm(model_path: Path, observation_space, trust: bool | None = None) -> ObsNorm | None:
    """VecNormalize statistics saved beside a model: ``vecnormalize.pkl`` in its folder, or in
    ``<folder>/SonarFollow-v0/`` (where RL Zoo puts it). None when there are none or they do not
    normalise observations; a file that is there but unreadable is refused, and so is one that
    needs more than :data:`SAFE_GLOBALS` to unpickle (unless trusted: :func:`model_trusted`)."""
    candidates = [model_path.parent / VECNORMALIZE_FILE, model_path.parent / "SonarFollow-v0" / VECNORMALIZE_FILE]
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        return None
    try:
        raw = found.read_bytes()
        try:
            vn = _safe_loads(raw)
        except _NeedsCode as need:
            if not model_trusted(trust):
                raise ModelError(f"{found}: loading it needs unpickling code from the file ({need.what}); "
                                 f"{TRUST_HINT}") from None
            vn = pickle.loads(raw)  # noqa: S301 — trusted by the user (--trust-model)
        if not getattr(vn, "norm_obs", True):
            return None
        rms = vn.obs_rms
        mean, var = np.asarray(rms.mean, np.float64), np.asarray(rms.var, np.float64)
        norm = ObsNorm(mean, var, float(vn.epsilon), float(vn.clip_obs),
                       np.asarray(observation_space.low, np.float64), np.asarray(observation_space.high, np.float64))
    except ModelError:
        raise
    except Exception as exc:  # noqa: BLE001 — pickle, attribute and type errors alike
        raise ModelError(f"{found} is not readable VecNormalize statistics ({type(exc).__name__}: {exc}); "
                         f"remove it only if the model was trained without VecNormalize") from None
    if mean.shape != observation_space.shape or var.shape != mean.shape or not np.all(np.isfinite(var)):
        raise ModelError(f"{found}: statistics of shape {mean.shape} do not fit the model's observations "
                         f"{observation_space.shape}")
    return norm


def _read_model_file(path: str | Path) -> tuple[Path, bytes]:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        return path, path.read_bytes()
    except OSError as exc:
        raise ModelError(f"{path} is not a readable PPO model ({_one_line(exc)})") from None


def load_model(path: str | Path, trust: bool | None = None, **kwargs):
    """An SB3 actor-critic model (PPO, else A2C) from a ``.zip``, with a clear error for anything
    else. ``kwargs`` go to SB3's ``load`` (``env=``, ``tensorboard_log=``, ...; ``device`` is
    "cpu" unless given).

    Loaded without running code from the file: every setting SB3 pickled is built by
    :class:`_SafeUnpickler` and handed to SB3 as its ``custom_objects``, so SB3 unpickles none
    (its weights it reads with torch's weights-only unpickler). A file that needs more is refused
    with one line naming what, unless ``trust`` (or :data:`TRUST_MODEL_ENV`): then it loads as
    SB3 loads it."""
    path, raw = _read_model_file(path)
    data = _read_data(path, _read_archive(path, raw, keep=("data",)))
    trust = model_trusted(trust)
    needs = _safe_objects(path, data)[1]
    if needs and not trust:
        for need in needs:
            _refuse_foreign_sb3_policy(path, need)
        raise ModelError(_trust_message(path, needs))
    from stable_baselines3 import A2C, PPO

    errors = []
    for algo in (PPO, A2C):
        custom = None if needs else _safe_objects(path, data)[0]  # fresh objects for each try
        try:
            return algo.load(io.BytesIO(raw), **{"device": "cpu", **kwargs}, custom_objects=custom)
        except Exception as exc:  # noqa: BLE001 — SB3 raises zipfile, pickle, torch and key errors alike
            errors.append(_one_line(exc))
    kind = _saved_policy_class(data)
    if kind is not None and kind not in {name.rpartition(".")[0] for name in ACTOR_CRITIC_POLICIES}:
        raise ModelError(f"{path} holds a policy from {kind}; only PPO or A2C actor-critic policies (MlpPolicy) "
                         f"can drive the robot")
    raise ModelError(f"{path} is not a readable PPO model ({errors[0]})")


def _saved_policy_class(data: dict) -> str | None:
    """The policy class's module as SB3 wrote it readable beside the pickle, if it did."""
    try:
        return str(data["policy_class"]["__module__"])
    except Exception:  # noqa: BLE001
        return None


def _actor_layers(path: Path, state: dict, policy: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The actor's (weight, bias) pairs from a policy's state dict: the Linear layers of
    ``mlp_extractor.policy_net`` (an activation between them: every other index), then
    ``action_net``."""
    import re

    import torch

    layer = re.compile(r"mlp_extractor\.policy_net\.(\d+)\.(weight|bias)")
    hidden: dict[int, dict[str, object]] = {}
    for key, value in state.items():
        if str(key).startswith("mlp_extractor.policy_net."):
            m = layer.fullmatch(str(key))
            if m is None:
                raise ModelError(f"{path}: {key} is not a Linear layer's weight or bias (Linear with ReLU or Tanh "
                                 f"only)")
            hidden.setdefault(int(m[1]), {})[m[2]] = value
    if "action_net.weight" not in state or "action_net.bias" not in state:
        raise ModelError(f"{policy.rpartition('.')[2]} is not an actor-critic MLP policy (PPO or A2C with MlpPolicy)")
    index = sorted(hidden)
    if index != list(range(0, 2 * len(index), 2)) or any(set(hidden[i]) != {"weight", "bias"} for i in index):
        raise ModelError(f"{path}: the actor's layers (mlp_extractor.policy_net indices {index}) are not Linear "
                         f"layers with an activation between them")
    pairs = [(hidden[i]["weight"], hidden[i]["bias"]) for i in index]
    pairs.append((state["action_net.weight"], state["action_net.bias"]))
    if not all(isinstance(t, torch.Tensor) for pair in pairs for t in pair):
        raise ModelError(f"{path} is not a readable PPO model (its policy.pth holds layers that are not tensors)")
    as_np = lambda t: t.detach().cpu().numpy().astype(np.float32)  # noqa: E731 — as actor_from_sb3_policy
    return [as_np(w) for w, _ in pairs], [as_np(b) for _, b in pairs]


def _actor_weights_only(path: Path, raw: bytes, trust: bool | None) -> ActorMLP:
    """The actor from a model zip's weights and its settings built by :class:`_SafeUnpickler`
    (policy class by name, policy_kwargs, observation space): ``_NeedsCode`` if those need more."""
    import inspect

    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    members = _read_archive(path, raw, keep=("data", "policy.pth"))
    data = _read_data(path, members)
    if "policy_class" not in data:
        raise ModelError(f"{path} is not a readable PPO model (no policy class recorded)")
    try:
        policy = _safe_value(path, data, "policy_class", policies_by_name=True)
    except _NeedsCode as need:
        _refuse_foreign_sb3_policy(path, need)
        raise
    if not isinstance(policy, _PolicyName):
        raise ModelError(f"{path} is not a readable PPO model (its policy class is {type(policy).__name__} {policy!r})")
    kwargs = _safe_value(path, data, "policy_kwargs", default={})
    if not isinstance(kwargs, dict):
        raise ModelError(f"{path} is not a readable PPO model (its policy_kwargs are not a dict)")
    if "policy.pth" not in members:
        raise ModelError(f"{path} is not a readable PPO model (no policy.pth in the archive)")
    try:
        state = torch.load(io.BytesIO(members["policy.pth"]), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 — torch's weights-only unpickler: its errors alike
        raise ModelError(f"{path} is not a readable PPO model (policy.pth: {_one_line(exc)})") from None
    if not isinstance(state, dict):
        raise ModelError(f"{path} is not a readable PPO model (its policy.pth is not a state dict)")
    weights, biases = _actor_layers(path, state, policy)
    act = None
    if len(weights) > 1:  # SB3's MlpExtractor: activation_fn() after every hidden Linear layer
        default = inspect.signature(ActorCriticPolicy.__init__).parameters["activation_fn"].default  # nn.Tanh
        fn = kwargs.get("activation_fn", default)
        names = {torch.nn.ReLU: "relu", torch.nn.Tanh: "tanh"}
        if fn not in names:
            raise ModelError(f"layer {getattr(fn, '__name__', fn)} is not supported (Linear with ReLU or Tanh only)")
        act = names[fn]
    space = _safe_value(path, data, "observation_space")
    if getattr(space, "shape", None) is None or len(space.shape) != 1:
        raise ModelError(f"{path} observes {space}; the robot's observation is a flat vector")
    return ActorMLP(weights, biases, act or "relu", str(path), load_obs_norm(path, space, trust))


def load_actor(path: str | Path, trust: bool | None = None) -> ActorMLP:
    """Load the actor of a trained PPO model (a ``.zip`` written by SB3), with the VecNormalize
    statistics saved beside it, if any.

    From the weights alone (torch's weights-only unpickler) and the few settings that say how to
    read them (the policy class by name, its activation, the observation space), built by
    :class:`_SafeUnpickler`: nothing else in the file is unpickled. The same actor, bit for bit,
    as :func:`actor_from_sb3_policy` of the loaded model. A file whose settings need more is
    refused, unless trusted (``trust`` or :data:`TRUST_MODEL_ENV`): then it loads as SB3 loads it."""
    path, raw = _read_model_file(path)
    try:
        return _actor_weights_only(path, raw, trust)
    except _NeedsCode as need:
        if not model_trusted(trust):
            raise ModelError(_trust_message(path, [need])) from None
    model = load_model(path, trust=True)  # the user trusts it: as SB3 loads it, the file's code run
    space = model.observation_space
    if getattr(space, "shape", None) is None or len(space.shape) != 1:
        raise ModelError(f"{path} observes {space}; the robot's observation is a flat vector")
    return actor_from_sb3_policy(model.policy, str(path), load_obs_norm(path, space, trust=True))


# -- where models are found --------------------------------------------------------------------
from sonarfollow.common.paths import POLICY_DIR  # noqa: E402
DEFAULT_MODEL = POLICY_DIR / "default" / "policy.zip"


def resolve_model(spec: str | Path | None) -> Path:
    """``None``/``"default"``: the shipped policy; a run folder: its best model; else the file."""
    if spec is None or str(spec) == "default":
        path = DEFAULT_MODEL
    else:
        path = Path(spec)
        if path.is_dir():
            names = ("best_model.zip", "final_model.zip", "policy.zip", "SonarFollow-v0.zip")  # the last: RL Zoo's
            for name in names:
                if (path / name).is_file():
                    return path / name
            raise ModelError(f"no {', '.join(names)} in {path}")
    if not path.is_file():
        raise ModelError(f"model not found: {path}")
    return path
