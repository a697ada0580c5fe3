"""Post-training int8 quantisation of the actor, and the integer reference that defines it.

The arithmetic (the C kernel in ``firmware/src/policy.c`` does exactly this):

* **Inputs** are the firmware's own integers, ``int16``, as :mod:`sonarfollow.contract`
  defines each observation feature (``raw · gain``: echo ticks, no echo = ``max_ticks``; the
  previous PWM command; period counters). The env's normalisation (``raw / raw_max``) is
  folded into the first layer's weights, so no input is rounded at all.
* **Weights** are int8, symmetric, one scale per output channel; **biases** int32 in the
  accumulator's units.
* **Accumulators** are int32. Requantisation to the next layer is a **rounding right shift**
  per channel, ``(acc + 2^(s−1)) >> s``, with the half-step folded into the bias, so the kernel
  shifts only: each channel's weight scale is chosen as a power of two times its output scale,
  which costs at most one bit of weight precision and makes requantisation a shift — no
  multiply, no int64 (which goes through libgcc on AVR; ``make -C firmware bench-requant``
  measures the candidates). The alternative — full-precision weights and a per-unit
  activation scale of weight scale · 2^shift — costs the activations that bit instead, and
  measured worse on the shipped policy (mean duty error 0.070 against 0.048), whose large
  second-layer weights amplify activation error.
* **Activations** are uint8 after ReLU, [0, 255], one scale per unit, calibrated (maximum)
  on rollouts of the float policy on the evaluation scenarios (seeds apart from the suite's);
  each unit's scale is folded into the next layer's weight columns.
* **Output** is int16 PWM duty units, saturated to ±255: duty = pwm / 255.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sonarfollow.export.actor import ActorMLP, ModelError, check_architecture
from sonarfollow.contract import PWM_MAX, ObservationSpec

ACT_MAX = 255
"""Hidden activations are uint8 after ReLU."""
MAX_SHIFT = 30
INT32_MAX = 2**31 - 1


@dataclass
class QLayer:
    w: np.ndarray  # int8 (out, in)
    b: np.ndarray  # int32 (out,)
    shift: np.ndarray  # uint8 (out,)
    lo: int
    hi: int


@dataclass
class QuantModel:
    layers: list[QLayer]
    inputs: ObservationSpec
    """The observation the policy was trained on (the firmware builds these inputs)."""
    act_scales: list[list[float]]
    """Per hidden layer and unit, the float value of one activation step."""
    source_digest: str
    golden_in: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))
    golden_out: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))

    @property
    def sizes(self) -> list[int]:
        return [self.layers[0].w.shape[1]] + [l.w.shape[0] for l in self.layers]

    def sram_bytes(self) -> int:
        """Working buffers of one inference: int16 input/output, uint8 hidden activations (x2)."""
        hidden = [l.w.shape[0] for l in self.layers[:-1]]
        return 2 * self.sizes[0] + 2 * self.sizes[-1] + 2 * (max(hidden) if hidden else 0)


def forward_int(q: QuantModel, x: np.ndarray) -> np.ndarray:
    """The integer reference: int inputs (N, n_in) → int16 PWM outputs (N, 2). Exact, no float."""
    a = np.atleast_2d(np.asarray(x, dtype=np.int64))
    for layer in q.layers:
        acc = a @ layer.w.astype(np.int64).T + layer.b.astype(np.int64)
        if np.any(np.abs(acc) > INT32_MAX):
            raise OverflowError("int32 accumulator overflow (the export's bound check should prevent this)")
        a = np.clip(np.right_shift(acc, layer.shift.astype(np.int64)), layer.lo, layer.hi)
    return a


def calibrate(actor: ActorMLP, obs: np.ndarray, percentile: float = 100.0) -> list[np.ndarray]:
    """Per hidden layer, the clipping point of each unit's ReLU output on ``obs``: its maximum
    (``percentile`` 100, the default) or that percentile of its outputs (larger outputs then
    saturate at 255, for a finer step on the rest)."""
    if not 50.0 <= percentile <= 100.0:
        raise ValueError(f"calibration percentile {percentile} is outside [50, 100]")
    x = np.asarray(obs, dtype=np.float64)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"calibration needs a non-empty (N, n_in) batch of observations, got shape {x.shape}")
    maxima = []
    for i, (w, b) in enumerate(zip(actor.weights, actor.biases)):
        x = x @ w.T.astype(np.float64) + b
        if i < len(actor.weights) - 1:
            x = np.maximum(x, 0.0)
            top = x.max(axis=0) if percentile >= 100.0 else np.percentile(x, percentile, axis=0)
            maxima.append(np.maximum(top, 1e-6))
    return maxima


DEFAULT_SEARCH_SCALES = True
"""Whether :func:`quantize` searches each hidden unit's clip point for the integer arithmetic
(:func:`search_clip_points`); measured better on the shipped policy (README), so on by default."""


def quantize(actor: ActorMLP, spec: ObservationSpec, calib_obs: np.ndarray, n_golden: int = 8,
             percentile: float = 100.0, search_scales: bool | None = None,
             act_max: list[np.ndarray] | None = None) -> QuantModel:
    """Quantise ``actor`` for the firmware's integer inputs, calibrated on ``calib_obs``: each
    hidden unit clipped at its ``percentile`` there (:func:`calibrate`), then, with
    ``search_scales`` (default :data:`DEFAULT_SEARCH_SCALES`), at the multiple of that clip point
    whose integer rounding tracks the float actor best (:func:`search_clip_points`). ``act_max``
    gives the clip points directly instead (no calibration, no search)."""
    check_architecture(actor)
    if actor.sizes[0] != spec.n:
        raise ModelError(f"the actor takes {actor.sizes[0]} inputs; the env config's observation has {spec.n} "
                         f"({', '.join(spec.names)})")
    if act_max is None and (DEFAULT_SEARCH_SCALES if search_scales is None else search_scales):
        act_max = search_clip_points(actor, spec, calib_obs, percentile=percentile)
    if act_max is not None:
        if [len(m) for m in act_max] != actor.sizes[1:-1] or any(np.any(~(np.asarray(m) > 0)) for m in act_max):
            raise ValueError("act_max: one positive clip point per hidden unit and layer")
        maxima = [np.asarray(m, dtype=np.float64) for m in act_max]
    else:
        maxima = calibrate(actor, calib_obs, percentile)
    act_scales = [m / ACT_MAX for m in maxima]  # per hidden unit: float value of one step
    s_in = spec.int_scales()  # per input column: float value of one integer unit
    x_max = spec.int_max()
    layers = []
    n = len(actor.weights)
    for i, (w, b) in enumerate(zip(actor.weights, actor.biases)):
        last = i == n - 1
        # fold the inputs' scales into the columns: the layer then sees integers of unit 1
        w = w.astype(np.float64) * s_in[None, :]
        b = b.astype(np.float64)
        s_out = np.full(w.shape[0], 1.0 / PWM_MAX) if last else act_scales[i]
        row_max = np.maximum(np.abs(w).max(axis=1), 1e-30)
        # weight unit sw = 2^-shift · s_out: the largest with |w| / sw <= 127, so that the
        # accumulator (unit sw) becomes the output (unit s_out) by a right shift alone
        shift = np.clip(np.floor(np.log2(127.0 * s_out / row_max)), 0, MAX_SHIFT).astype(np.int64)
        sw = np.ldexp(s_out, -shift)
        wq = np.clip(np.rint(w / sw[:, None]), -127, 127).astype(np.int8)
        # the rounding half-step of the requantisation shift is folded into the bias, so the
        # kernel's requantisation is a plain arithmetic shift: floor((acc + 2^(s-1)) / 2^s)
        bq = np.rint(b / sw) + np.where(shift > 0, np.ldexp(1.0, np.maximum(shift - 1, 0)), 0.0)
        if np.any(np.abs(bq) > INT32_MAX // 2):
            raise ModelError(f"layer {i}: a bias does not fit the int32 accumulator")
        lo, hi = (-PWM_MAX, PWM_MAX) if last else (0, ACT_MAX)
        layer = QLayer(wq, bq.astype(np.int32), shift.astype(np.uint8), lo, hi)
        bound = np.abs(wq.astype(np.int64)) @ x_max.astype(np.int64) + np.abs(layer.b.astype(np.int64)) + (1 << MAX_SHIFT)
        if np.any(bound > INT32_MAX):
            raise ModelError(f"layer {i}: the int32 accumulator could overflow (bound {int(bound.max())})")
        layers.append(layer)
        if not last:
            s_in, x_max = act_scales[i], np.full(w.shape[0], ACT_MAX)
    q = QuantModel(layers, spec, [a.tolist() for a in act_scales], actor.digest())
    # golden vectors for the firmware's boot self-test: a spread of calibration inputs
    ints = spec.ints_from_obs(calib_obs)
    idx = np.linspace(0, len(ints) - 1, n_golden).astype(int)
    q.golden_in = ints[idx]
    q.golden_out = forward_int(q, q.golden_in)
    return q


CALIBRATION_DOMAINS = ("config", "nominal", "randomized", "both")
DEFAULT_CALIBRATION_DOMAINS = "config"
"""Rollouts to calibrate on: as the env config says (its domain randomisation on or off), forced
nominal, forced randomised, or both sets together (see the README's comparison)."""


def calibration_observations(actor: ActorMLP, env_cfg, episodes_per_scenario: int = 2, seed: int = 900_000,
                             domains: str | None = None) -> np.ndarray:
    """Observations of the float policy driving every evaluation scenario, on seeds that are
    neither training nor suite seeds, in the ``domains`` of :data:`CALIBRATION_DOMAINS`
    (default :data:`DEFAULT_CALIBRATION_DOMAINS`)."""
    domains = DEFAULT_CALIBRATION_DOMAINS if domains is None else domains
    if domains not in CALIBRATION_DOMAINS:
        raise ValueError(f"calibration domains {domains!r}: one of {', '.join(CALIBRATION_DOMAINS)}")
    if domains == "both":
        return np.concatenate([calibration_observations(actor, env_cfg, episodes_per_scenario, seed, d)
                               for d in ("nominal", "randomized")])
    if domains != "config":
        from sonarfollow.envs.robustness import with_randomization

        env_cfg = with_randomization(env_cfg, domains == "randomized")
    return rollout_observations(actor.act, env_cfg, seed, episodes_per_scenario)


def rollout_steps(policy, env_cfg, seed_base: int, episodes_per_scenario: int = 1):
    """``policy`` (obs → duty) driving every scenario of ``env_cfg`` in closed loop, scenario i
    episode k on seed ``seed_base + 100·i + k``: per step (episode number, the observation acted
    on, the step's info)."""
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    env = SonarFollowEnv(env_cfg)
    episode = 0
    for i, sc in enumerate(env_cfg.episode.scenarios):
        for k in range(episodes_per_scenario):
            obs, _ = env.reset(seed=seed_base + 100 * i + k, options={"scenario": sc})
            done = False
            while not done:
                acted = obs
                obs, _, term, trunc, info = env.step(policy(obs))
                done = term or trunc
                yield episode, acted, info
            episode += 1


def rollout_observations(policy, env_cfg, seed_base: int, episodes_per_scenario: int = 1) -> np.ndarray:
    """The observations of :func:`rollout_steps`."""
    out = [obs for _, obs, _ in rollout_steps(policy, env_cfg, seed_base, episodes_per_scenario)]
    return np.asarray(out, dtype=np.float32)


# -- the int8 model as data (weights only: the export's policy.json carries it) ------------------
def model_to_dict(q: QuantModel) -> dict:
    """``q`` as plain JSON data: integer arrays as nested lists, the observation by its signature."""
    return {"inputs_signature": q.inputs.signature(), "source_digest": q.source_digest,
            "act_scales": q.act_scales,
            "layers": [{"w": l.w.tolist(), "b": l.b.tolist(), "shift": l.shift.tolist(), "lo": int(l.lo),
                        "hi": int(l.hi)} for l in q.layers],
            "golden_in": np.asarray(q.golden_in).tolist(), "golden_out": np.asarray(q.golden_out).tolist()}


def _ints(values, dtype, what: str) -> np.ndarray:
    """An integer array of ``dtype`` from JSON lists, refused if any value is not an integer of it."""
    a = np.asarray(values)
    info = np.iinfo(dtype)
    if a.size and (a.dtype.kind not in "iu" or a.min() < info.min or a.max() > info.max):
        raise ModelError(f"{what}: expected {np.dtype(dtype).name} integers")
    return a.astype(dtype)


def model_from_dict(data: dict, spec: ObservationSpec) -> QuantModel:
    """The :class:`QuantModel` :func:`model_to_dict` wrote, for the observation ``spec`` (its
    signature must be the one recorded); the golden vectors must come out of the weights."""
    try:
        if data["inputs_signature"] != spec.signature():
            raise ModelError(f"the int8 model was exported for the observation {data['inputs_signature']!r}, "
                             f"not {spec.signature()!r}")
        layers = [QLayer(_ints(l["w"], np.int8, f"layer {i} weights"), _ints(l["b"], np.int32, f"layer {i} biases"),
                         _ints(l["shift"], np.uint8, f"layer {i} shifts"), int(l["lo"]), int(l["hi"]))
                  for i, l in enumerate(data["layers"])]
        q = QuantModel(layers, spec, data["act_scales"], str(data["source_digest"]),
                       _ints(data["golden_in"], np.int64, "golden inputs"),
                       _ints(data["golden_out"], np.int64, "golden outputs"))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"not an int8 model record (missing or malformed {exc})") from None
    if not np.array_equal(forward_int(q, q.golden_in), q.golden_out):
        raise ModelError("the int8 model misses its own golden vectors")
    return q


# -- the clip-point search ------------------------------------------------------------------------
# Choose each hidden unit's activation clip point for the integer arithmetic, not only for its
# range.
# 
# The requantisation is a shift, so a unit's weight step is a power of two times its activation
# step (``quantize``): where a unit's clip point falls between two powers of two decides how its
# weights round, and its scale folds into the next layer's columns too. A clip point from
# calibration alone is therefore one arbitrary point of a sawtooth. This search tries, unit by
# unit, a few clip points at and above the calibrated one (gains in [1, 2): one octave covers
# every rounding grid) and keeps a gain when the int8 actor's output, computed by the exact
# integer reference, moves closer to the float actor's on the calibration observations (mean
# squared duty error). Coordinate descent over a deterministic subsample, no training.
GAINS = (1.0, 2 ** 0.25, 2 ** 0.5, 2 ** 0.75)
"""Candidate clip-point gains: four per octave."""
MAX_ROWS = 3000
"""Calibration observations the search scores on (an evenly spaced subsample beyond that)."""


def search_clip_points(actor: ActorMLP, spec: ObservationSpec, calib_obs: np.ndarray, sweeps: int = 2,
                       gains: tuple[float, ...] = GAINS, percentile: float = 100.0,
                       report: dict | None = None, target: np.ndarray | None = None) -> list[np.ndarray]:
    """Per hidden unit the clip point (calibrated point x a gain of ``gains``) that minimises
    the mean squared duty error on ``calib_obs``: against the actor's own duty, or ``target``
    (N, 2; e.g. the trained policy's, when ``actor`` is its fine-tuned copy). ``report`` (a dict)
    receives the error before and after."""
    obs = np.asarray(calib_obs)
    base = calibrate(actor, obs, percentile)
    if target is not None and np.shape(target) != (len(obs), 2):
        raise ValueError(f"target: one duty pair per calibration observation, got shape {np.shape(target)}")
    rows = np.linspace(0, len(obs) - 1, MAX_ROWS).astype(int) if len(obs) > MAX_ROWS else np.arange(len(obs))
    obs = obs[rows]
    ints = spec.ints_from_obs(obs)
    target = np.clip(actor.forward(obs) if target is None else np.asarray(target)[rows], -1.0, 1.0)
    g = [np.ones(len(m)) for m in base]

    def loss() -> float:
        q = quantize(actor, spec, obs[:1], n_golden=1, act_max=[m * k for m, k in zip(base, g)])
        return float(np.mean((forward_int(q, ints) / PWM_MAX - target) ** 2))

    before = best = loss()
    for _ in range(sweeps):
        improved = False
        for layer in range(len(g)):
            for unit in range(len(g[layer])):
                keep = g[layer][unit]
                for cand in gains:
                    if cand == keep:
                        continue
                    g[layer][unit] = cand
                    val = loss()
                    if val < best - 1e-12:
                        best, keep, improved = val, cand, True
                g[layer][unit] = keep
        if not improved:
            break
    if report is not None:
        report.update(mse_before=before, mse_after=best, gains=[k.tolist() for k in g])
    return [m * k for m, k in zip(base, g)]
