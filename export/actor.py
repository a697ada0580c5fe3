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


def load_obs_norm(model_path: Path, observation_space) -> ObsNorm | None:
    """VecNormalize statistics saved beside a model: ``vecnormalize.pkl`` in its folder, or in
    ``<folder>/SonarFollow-v0/`` (where RL Zoo puts it). None when there are none or they do not
    normalise observations; a file that is there but unreadable is refused."""
    import pickle

    candidates = [model_path.parent / VECNORMALIZE_FILE, model_path.parent / "SonarFollow-v0" / VECNORMALIZE_FILE]
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        return None
    try:
        with open(found, "rb") as fh:
            vn = pickle.load(fh)  # noqa: S301 — the user's own training artefact, like the model zip
        if not getattr(vn, "norm_obs", True):
            return None
        rms = vn.obs_rms
        mean, var = np.asarray(rms.mean, np.float64), np.asarray(rms.var, np.float64)
        norm = ObsNorm(mean, var, float(vn.epsilon), float(vn.clip_obs),
                       np.asarray(observation_space.low, np.float64), np.asarray(observation_space.high, np.float64))
    except Exception as exc:  # noqa: BLE001 — pickle, attribute and type errors alike
        raise ModelError(f"{found} is not readable VecNormalize statistics ({type(exc).__name__}: {exc}); "
                         f"remove it only if the model was trained without VecNormalize") from None
    if mean.shape != observation_space.shape or var.shape != mean.shape or not np.all(np.isfinite(var)):
        raise ModelError(f"{found}: statistics of shape {mean.shape} do not fit the model's observations "
                         f"{observation_space.shape}")
    return norm


def load_model(path: str | Path):
    """An SB3 actor-critic model (PPO, else A2C) from a ``.zip``, with a clear error for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    from stable_baselines3 import A2C, PPO

    errors = []
    for algo in (PPO, A2C):
        try:
            return algo.load(path, device="cpu")
        except Exception as exc:  # noqa: BLE001 — SB3 raises zipfile, pickle, torch and key errors alike
            errors.append(f"{type(exc).__name__}: {exc}")
    kind = _saved_policy_class(path)
    if kind is not None and kind != "stable_baselines3.common.policies":
        raise ModelError(f"{path} holds a policy from {kind}; only PPO or A2C actor-critic policies (MlpPolicy) "
                         f"can drive the robot")
    raise ModelError(f"{path} is not a readable PPO model ({errors[0]})")


def _saved_policy_class(path: Path) -> str | None:
    """The policy class name SB3 recorded in a model zip, if the zip is readable at all."""
    import json
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
        return str(data["policy_class"]["__module__"])
    except Exception:  # noqa: BLE001
        return None


def load_actor(path: str | Path) -> ActorMLP:
    """Load the actor of a trained PPO model (a ``.zip`` written by SB3), with the VecNormalize
    statistics saved beside it, if any."""
    path = Path(path)
    model = load_model(path)
    space = model.observation_space
    if getattr(space, "shape", None) is None or len(space.shape) != 1:
        raise ModelError(f"{path} observes {space}; the robot's observation is a flat vector")
    return actor_from_sb3_policy(model.policy, str(path), load_obs_norm(path, space))


# -- where models are found --------------------------------------------------------------------
POLICY_DIR = Path(__file__).resolve().parent.parent / "agents" / "policies"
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
