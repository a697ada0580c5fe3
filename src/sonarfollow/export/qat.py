"""Quantisation-aware fine-tuning (QAT) of the actor through the exact integer arithmetic.

Post-training quantisation (:func:`~sonarfollow.export.quantize.quantize`) rounds a float actor
that never saw its own rounding; small duty errors then compound in closed loop, more for some
policies than for others. QAT fine-tunes the actor's float weights *through* the integer
pipeline, so that what the firmware computes — not the float actor — tracks the trained
policy:

* :class:`FakeQuantActor` is a torch forward of the actor that performs, step for step, the
  integer pipeline :func:`quantize` builds and :func:`forward_int` runs: the inputs' column
  scales folded into the first layer, a power-of-two weight step per row (``2^−shift`` times the
  row's output step), weights rounded and clipped to ±127, biases rounded with the
  requantisation's half-step added, int32 accumulation, the rounding shift, the clip to
  [0, 255] (hidden, uint8) or ±255 (output, PWM). Everything is float64 on integer values, which
  is exact here (|acc| < 2^31 ≪ 2^53; a shift is a division by a power of two). Its output
  therefore equals ``forward_int(quantize(fq.to_actor(), spec, …, act_max=fq.act_max))`` bit
  for bit (``tests/export/test_qat.py``, 10,000 inputs). Gradients pass the roundings and the
  shift's floor unchanged (straight-through estimator); the clips pass them only inside their
  range. The shifts are discrete and recomputed from the weights on every forward, exactly as
  :func:`quantize` chooses them. The clip points (one per hidden unit) are kept fixed: those of
  the clip-point search (export/quantize.py: search_clip_points) on the float policy's rollouts.
* The objective is distillation with DAgger (:func:`qat_finetune`): the float actor labels
  every observation; each round rolls out the current *int8* policy (closed loop, the integer
  reference driving; post-training quantisation in the first round), adds what it visited to
  the float policy's own closed-loop rollouts, labelled by the float actor, and fits again.
  Rollouts run in the env config the policy was trained with (its domain randomisation), on
  seeds apart from training (< 900,000), calibration (900,000+), validation and the suite.
  Every round's int8 policy is scored on the observations *it* visits on fresh seeds before
  they are fitted (its on-policy duty error); the best round wins, round 0 being plain PTQ with
  the same clip points and calibrated in the same (training) world, so QAT never returns a
  model worse than that PTQ by that measure (``int8-ptq`` calibrates in the evaluation world).
* A second fine-tuning also fits the policy's **no-echo fixed points** (``search_states``,
  :func:`search_schedules`): what it drives when the leader is gone and only its memory and
  previous duty still move. The export runs both and keeps the one whose int8 policy drives
  best in closed loop (:func:`quantize_with_qat`, :func:`closed_loop_quality`).

Deterministic: seeded from one seed, float64, torch on one thread.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sonarfollow.contract import NO_ECHO, PWM_MAX, InputState, ObservationSpec
from sonarfollow.export.actor import ActorMLP, ModelError, check_architecture
from sonarfollow.export.quantize import (ACT_MAX, MAX_SHIFT, QuantModel, forward_int, quantize, rollout_observations,
                                        rollout_steps)

QAT_SEED_BASE = 920_000
"""DAgger rollouts: round r, scenario i, episode k on ``QAT_SEED_BASE + 10,000·r + 100·i + k``
(below the suite's 1,000,000, above training's and calibration's seeds)."""
SELECT_SEED_BASE = 975_000
"""The closed-loop choice between the fine-tunings: scenario i, episode k on ``975,000 + 100·i + k``."""
SELECT_MARGIN = 0.05
"""How much better (in :func:`closed_loop_quality`) the no-echo fine-tuning must drive to be
kept instead of plain distillation: the choice's own noise, measured on the shipped policy, whose
no-echo fit scored 0.04 above plain distillation on these seeds and 0.05 below it on 90 others."""
HELD_OUT_SEED_BASE = 980_000
"""Held-out rollouts for the reported duty error (:func:`rollout_duty_error`)."""
DEFAULT_QAT = True
"""Whether the export and the int8 agent fine-tune. On, measured on six fresh default-budget
policies (README, "Quantisation-aware fine-tuning"): the mean |int8 − float| RMS gap error over
the six is 13 % with QAT against 23 % post-training (last round's three: +3.9 / +2.4 / +53.6 %
against +20.5 / −0.3 / +55.7 %; this round's three: −0.9 / +1.1 / −16.1 % against +6.6 / +35.6 /
−17.3 %), and the in-band time of the worst policy stays within 0.3 points of float (PTQ: −5.8).
The residue is policies whose closed loop turns on one LSB of output (``leaving_cones``)."""


@dataclass(frozen=True)
class QATConfig:
    """The fine-tuning's budget and optimiser (defaults: ≈ 16 s of CPU a fine-tuning for a 12-16-16-2
    actor; the export's two and their closed-loop choice ≈ 60 s)."""

    rounds: int = 4
    """DAgger rounds, each: roll out the current int8 policy (the post-training one first), add
    what it visited to the float policy's rollouts, refit; the int8 policy after the last fit is
    rolled out and scored too. At most 5, so the rounds' seeds stay below the held-out ones."""
    episodes_per_scenario: int = 1
    """Int8-policy episodes per scenario and round (at most 99: seeds step by 100 a scenario)."""
    epochs: int = 20
    """Passes over the aggregated data per round."""
    batch_size: int = 256
    learning_rate: float = 1e-5
    seed: int = 0
    max_rows: int = 200_000
    """Observations kept at most (the oldest float-policy rows stay; later rounds subsample)."""
    search_states: bool = False
    """Fit and score the lost leader's states too (:func:`search_schedules`): the float policy's
    no-echo fixed points and each round's int8 policy's own join the data, and a round's score
    is its on-policy mean squared duty error plus that of its no-echo fixed points against the
    float policy's (each driving on its own previous duty). For :func:`qat_finetune`; the
    export's :func:`quantize_with_qat` runs both settings whenever ``select_episodes`` > 0,
    whatever this says."""
    search_weight: int = 16
    """How many times each no-echo row enters the fit."""
    select_episodes: int = 10
    """Per scenario, the closed-loop episodes that choose between the two fine-tunings
    (:func:`quantize_with_qat`; 0: the plain one alone). At most 99."""
    search_clip_points: bool = False
    """After each fit, search the clip points again for the fine-tuned weights against the
    trained policy's duty (export/quantize.py: search_clip_points with ``target``)."""

    def __post_init__(self):
        for name in ("rounds", "episodes_per_scenario", "epochs", "batch_size", "max_rows", "search_weight",
                     "select_episodes"):
            v = getattr(self, name)
            lo = 0 if name in ("rounds", "select_episodes") else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"QAT {name} must be an integer ≥ {lo}, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"QAT seed must be a non-negative integer, got {self.seed!r}")
        for name in ("search_states", "search_clip_points"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"QAT {name} must be true or false, got {getattr(self, name)!r}")
        if self.rounds > (HELD_OUT_SEED_BASE - QAT_SEED_BASE) // 10_000 - 1:
            raise ValueError(f"QAT rounds must be at most 5 (their seeds reach the held-out ones), got {self.rounds}")
        for name in ("episodes_per_scenario", "select_episodes"):
            if getattr(self, name) > 99:
                raise ValueError(f"QAT {name} must be at most 99, got {getattr(self, name)}")
        lr = self.learning_rate
        if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr <= 1:
            raise ValueError(f"QAT learning_rate must be in (0, 1], got {lr!r}")


def resolve_qat(qat) -> bool:
    """The ``qat`` option as given (``None``: :data:`DEFAULT_QAT`), refusing anything but a bool
    (or the words on/off, true/false of a command line)."""
    if qat is None:
        return DEFAULT_QAT
    if isinstance(qat, bool):
        return qat
    if isinstance(qat, str) and qat.lower() in ("on", "true", "yes", "1", "off", "false", "no", "0"):
        return qat.lower() in ("on", "true", "yes", "1")
    raise ValueError(f"qat option {qat!r}: on or off (true/false)")


# -- the fake-quant forward --------------------------------------------------------------------
def _torch():
    import torch

    return torch


def _ste_round(x):
    torch = _torch()
    return x + (torch.round(x) - x).detach()


def _ste_floor(x):
    torch = _torch()
    return x + (torch.floor(x) - x).detach()


def _shift_and_step(w: np.ndarray, s_out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the requantisation shift and the weight step, as :func:`quantize` picks them."""
    row_max = np.maximum(np.abs(w).max(axis=1), 1e-30)
    shift = np.clip(np.floor(np.log2(127.0 * s_out / row_max)), 0, MAX_SHIFT).astype(np.int64)
    return shift, np.ldexp(s_out, -shift)


class FakeQuantActor:
    """The actor's integer pipeline in torch with straight-through gradients: trainable float32
    weights (as an :class:`ActorMLP` stores them), fixed clip points ``act_max``."""

    def __init__(self, actor: ActorMLP, spec: ObservationSpec, act_max: list[np.ndarray]):
        torch = _torch()
        check_architecture(actor)
        if actor.sizes[0] != spec.n:
            raise ModelError(f"the actor takes {actor.sizes[0]} inputs; the observation has {spec.n}")
        if [len(m) for m in act_max] != actor.sizes[1:-1] or any(np.any(~(np.asarray(m) > 0)) for m in act_max):
            raise ValueError("act_max: one positive clip point per hidden unit and layer")
        self.spec = spec
        self.source = actor.source
        self.act_max = [np.asarray(m, dtype=np.float64) for m in act_max]
        self.weights = [torch.nn.Parameter(torch.tensor(np.asarray(w, np.float32))) for w in actor.weights]
        self.biases = [torch.nn.Parameter(torch.tensor(np.asarray(b, np.float32))) for b in actor.biases]

    def parameters(self):
        return [*self.weights, *self.biases]

    def to_actor(self) -> ActorMLP:
        return ActorMLP([w.detach().numpy().copy() for w in self.weights],
                        [b.detach().numpy().copy() for b in self.biases], "relu", self.source)

    def quantize(self, calib_obs: np.ndarray, n_golden: int = 8) -> QuantModel:
        """The integer model this forward computes (``quantize`` with these clip points)."""
        return quantize(self.to_actor(), self.spec, calib_obs, n_golden=n_golden, act_max=self.act_max)

    def forward(self, x_int):
        """Integer inputs (N, n_in; any numeric tensor or array) → PWM (N, 2), float64 tensor
        holding exactly the integers :func:`forward_int` returns."""
        torch = _torch()
        a = torch.as_tensor(np.asarray(x_int, np.float64) if not torch.is_tensor(x_int) else x_int,
                            dtype=torch.float64)
        s_in = self.spec.int_scales().astype(np.float64)
        n = len(self.weights)
        for i, (w32, b32) in enumerate(zip(self.weights, self.biases)):
            last = i == n - 1
            s_out = np.full(w32.shape[0], 1.0 / PWM_MAX) if last else self.act_max[i] / ACT_MAX
            w = w32.to(torch.float64) * torch.from_numpy(s_in)[None, :]
            shift, sw = _shift_and_step(w.detach().numpy(), s_out)
            sw_t = torch.from_numpy(sw)
            wq = torch.clamp(_ste_round(w / sw_t[:, None]), -127, 127)
            half = torch.from_numpy(np.where(shift > 0, np.ldexp(1.0, np.maximum(shift - 1, 0)), 0.0))
            bq = _ste_round(b32.to(torch.float64) / sw_t) + half
            acc = a @ wq.T + bq
            lo, hi = (-PWM_MAX, PWM_MAX) if last else (0, ACT_MAX)
            a = torch.clamp(_ste_floor(acc / torch.from_numpy(np.ldexp(1.0, shift))), lo, hi)
            if not last:
                s_in = s_out
        return a

    __call__ = forward


# -- data: closed-loop rollouts ---------------------------------------------------------------
def training_env_config(model_path: str | Path | None, fallback):
    """The env config a model was trained with: the ``env`` of the ``config.yaml`` its training
    run wrote beside it; ``fallback`` (with its own randomisation setting) when there is none."""
    if model_path is None:
        return fallback
    run_cfg = Path(model_path).parent / "config.yaml"
    if not run_cfg.is_file():
        warnings.warn(f"{model_path}: no config.yaml beside it (a training run writes one), so int8 is calibrated "
                      f"and fine-tuned in the given env config, not in the world the model was trained in",
                      RuntimeWarning, stacklevel=2)
        return fallback
    from sonarfollow.common.config import read_yaml
    from sonarfollow.envs.config import env_config_from_saved

    data = read_yaml(run_cfg)
    if not isinstance(data, dict) or not isinstance(data.get("env"), dict):
        raise ModelError(f"{run_cfg}: a training run's config.yaml holds an 'env' mapping; this one does not")
    return env_config_from_saved(data["env"], f"{run_cfg} (env)")


def int8_policy(q: QuantModel):
    """The integer reference as a closed-loop policy (obs → duty), as the int8 agent drives."""
    return lambda obs: (forward_int(q, q.inputs.ints_from_obs(obs))[0] / PWM_MAX).astype(np.float32)


def duty_error(actor: ActorMLP, q: QuantModel, obs: np.ndarray) -> dict[str, float]:
    """|float − int8| duty over ``obs`` (duty units): mean, p99, max, and n."""
    err = np.abs(actor.act(obs) - forward_int(q, q.inputs.ints_from_obs(obs)) / PWM_MAX)
    return {"mean": float(err.mean()), "p99": float(np.percentile(err, 99)), "max": float(err.max()),
            "n": int(err.size)}


def rollout_duty_error(actor: ActorMLP, q: QuantModel, env_cfg, episodes_per_scenario: int = 2,
                       seed_base: int = HELD_OUT_SEED_BASE) -> dict[str, float]:
    """The duty error where it matters: on the observations the *int8* policy visits driving
    every scenario (closed loop, seeds of :data:`HELD_OUT_SEED_BASE`), against the float actor."""
    return duty_error(actor, q, rollout_observations(int8_policy(q), env_cfg, seed_base, episodes_per_scenario))


# -- data: the lost leader's states ------------------------------------------------------------
SEARCH_HOLD_PERIODS = 10
"""Periods a search sequence holds its last echo pair before the echoes stop (fills the history
and lets the previous duty settle to what the policy drives there)."""
SEARCH_TAIL_PERIODS = 20
"""Periods a search sequence runs past the saturation of ``since_echo`` (its fixed point)."""


def search_schedules(spec: ObservationSpec, calib_obs: np.ndarray, levels: int = 4,
                     lead: int = 10) -> list[list[tuple[int, int]]]:
    """Reading-pair sequences of a leader lost: hold a last echo pair, stop echoing (on one
    side ``lead`` periods before the other, or on both at once), then no echo until the memory
    saturates and past it. The last echoes are ``levels`` quantiles of the echo ticks in
    ``calib_obs`` per side, and "never echoed"; every combination.

    Why: with no echo the observation stops moving but for the memory and the previous duty, so
    what the policy drives is the fixed point of ``duty → policy(…, duty)`` — one point of the
    input space that decides where the robot searches for seconds. A small int8 error there
    moves the fixed point and turns the search into another curve (measured: a policy whose
    float search finds the leader in all 20 validation episodes of ``absent_then_appearing``
    loses it in 15 in int8). These states are rare in rollouts, so :func:`qat_finetune` with
    ``search_states`` fits them (their last :data:`SEARCH_TAIL_PERIODS`, past the memory's
    saturation) and scores each round on them explicitly."""
    mt = spec.max_ticks
    ranges = [f for f in spec.features if f.kind == "RANGE" and f.lag == 0]
    per_side = []
    for side in (0, 1):
        cols = [spec.index(f.name) for f in ranges if f.side == side]
        ticks = np.rint(np.asarray(calib_obs)[:, cols].ravel() * mt) if cols else np.empty(0)
        echoes = ticks[(ticks > NO_ECHO) & (ticks < mt)]
        q = np.unique(np.rint(np.quantile(echoes, np.linspace(0.1, 0.9, levels)))).astype(int) if echoes.size else []
        per_side.append([*map(int, q), mt])
    out = []
    tail = spec.memory_periods + SEARCH_TAIL_PERIODS
    for tl in per_side[0]:
        for tr in per_side[1]:
            leads = [(tl, tr)]
            if tl < mt and tr < mt:  # or one side keeps its echo a little longer
                leads += [(tl, NO_ECHO), (NO_ECHO, tr)]
            for pair in leads:
                out.append([(tl, tr)] * SEARCH_HOLD_PERIODS + [pair] * lead + [(NO_ECHO, NO_ECHO)] * tail)
    return [[(t if t < mt else NO_ECHO, u if u < mt else NO_ECHO) for t, u in seq] for seq in out]


def search_rollout(policy, spec: ObservationSpec, schedules: list[list[tuple[int, int]]]) -> tuple[np.ndarray, np.ndarray]:
    """``policy`` (batch of obs → duties) driving the firmware's input state machine through each
    schedule (all of one length), its previous duty fed back as the env does: observations
    (T, S, n) and duties (T, S, 2), period by period."""
    if len({len(sc) for sc in schedules}) != 1:
        raise ValueError("search schedules must all have the same length")
    states = [InputState(spec) for _ in schedules]
    obs_all, act_all = [], []
    for k in range(len(schedules[0])):
        for st, sc in zip(states, schedules):
            st.push(sc[k])
        obs = np.stack([st.observation() for st in states])
        act = np.asarray(policy(obs), np.float64)
        for st, a in zip(states, act):
            st.set_prev(float(a[0]), float(a[1]))
        obs_all.append(obs)
        act_all.append(act)
    return np.stack(obs_all).astype(np.float32), np.stack(act_all)


# -- the fine-tuning ---------------------------------------------------------------------------
@dataclass
class QATResult:
    actor: ActorMLP
    """The fine-tuned float weights (quantised with ``act_max`` they give ``q``)."""
    act_max: list[np.ndarray]
    q: QuantModel
    history: list[dict] = field(default_factory=list)
    """Per round: on-policy duty error of that round's int8 policy (mean squared, mean), rows."""
    best_round: int = 0
    config: dict = field(default_factory=dict)
    variant: str = "distil"
    """Which fine-tuning this is (:data:`VARIANTS`)."""
    selection: dict = field(default_factory=dict)
    """Per variant, its :func:`closed_loop_quality` (empty when there was no choice)."""


VARIANTS = ("distil", "distil+search")
"""The fine-tunings the export chooses between: DAgger distillation alone, and with the no-echo
fixed points (``search_states``)."""


def fit(fq: FakeQuantActor, obs: np.ndarray, target: np.ndarray, epochs: int, batch_size: int,
        learning_rate: float, seed: int) -> tuple[float, float]:
    """Fit the fake-quant actor's duty (PWM / 255) to ``target`` (N, 2) by mean squared error:
    Adam on minibatches through the straight-through gradients, and after every epoch the
    exact integer loss on all of ``obs``; the weights of the best epoch (or the starting ones)
    are kept. The integer loss is piecewise constant and rugged (one LSB of a first-layer weight
    that meets echo ticks of thousands moves an activation by several steps, which the second
    layer's large weights amplify), so STE steps do not descend it monotonically: keeping the
    best is what makes a fit never worse than where it started. Returns (loss before, after)."""
    torch = _torch()
    gen = torch.Generator().manual_seed(seed)
    x = torch.from_numpy(fq.spec.ints_from_obs(obs).astype(np.float64))
    y = torch.from_numpy(np.asarray(target, np.float64))
    opt = torch.optim.Adam(fq.parameters(), lr=learning_rate)

    def full_loss() -> float:
        with torch.no_grad():
            return float(torch.mean((fq(x) / PWM_MAX - y) ** 2))

    start = best = full_loss()
    best_params = [p.detach().clone() for p in fq.parameters()]
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        for lo in range(0, len(x), batch_size):
            idx = perm[lo:lo + batch_size]
            loss = torch.mean((fq(x[idx]) / PWM_MAX - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        val = full_loss()
        if val < best:
            best, best_params = val, [p.detach().clone() for p in fq.parameters()]
    with torch.no_grad():
        for p, b in zip(fq.parameters(), best_params):
            p.copy_(b)
    return start, best


def _check_inputs(actor: ActorMLP, spec: ObservationSpec, train_env_cfg) -> None:
    check_architecture(actor)
    if ObservationSpec.from_env(train_env_cfg).signature() != spec.signature():
        raise ModelError("the training env config's observation differs from the export's "
                         f"({ObservationSpec.from_env(train_env_cfg).names} vs {spec.names})")


def qat_finetune(actor: ActorMLP, spec: ObservationSpec, train_env_cfg, cfg: QATConfig | None = None,
                 calib_obs: np.ndarray | None = None, act_max: list[np.ndarray] | None = None,
                 log=None) -> QATResult:
    """Distil ``actor`` into its own int8 arithmetic with DAgger (the module's docstring).
    ``calib_obs``: the float policy's rollouts (default: :func:`calibration_observations` in
    ``train_env_cfg``); ``act_max``: the clip points (default: the clip-point search on them)."""
    torch = _torch()
    from sonarfollow.export.quantize import calibration_observations
    from sonarfollow.export.quantize import search_clip_points

    cfg = cfg or QATConfig()
    _check_inputs(actor, spec, train_env_cfg)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if calib_obs is None:
            calib_obs = calibration_observations(actor, train_env_cfg)
        if act_max is None:
            act_max = search_clip_points(actor, spec, calib_obs)
        fq = FakeQuantActor(actor, spec, act_max)
        rng = np.random.default_rng(cfg.seed)
        schedules = search_schedules(spec, calib_obs) if cfg.search_states else []
        base = np.asarray(calib_obs, np.float32)
        if schedules:  # the float policy's search at its fixed points, weighted
            search_obs, search_target = (a[-SEARCH_TAIL_PERIODS:] for a in search_rollout(actor.act, spec, schedules))
            base = np.concatenate([base, *[search_obs.reshape(-1, spec.n)] * cfg.search_weight])
        if cfg.max_rows < len(base):
            raise ValueError(f"QAT max_rows {cfg.max_rows} is below the {len(base)} calibration and search rows it keeps")
        obs = base
        best_q = fq.quantize(calib_obs)
        best = (np.inf, 0, fq.to_actor(), best_q, fq.act_max)
        history = []
        for r in range(cfg.rounds + 1):
            q = fq.quantize(calib_obs) if r else best_q
            # the int8 policy of this round drives on fresh seeds: its on-policy error, then data
            visited = rollout_observations(int8_policy(q), train_env_cfg, QAT_SEED_BASE + 10_000 * r,
                                           cfg.episodes_per_scenario)
            e = duty_error(actor, q, visited)
            mse = float(np.mean((actor.act(visited) - forward_int(q, spec.ints_from_obs(visited)) / PWM_MAX) ** 2))
            entry = {"round": r, "on_policy_mse": mse, "on_policy_mean": e["mean"], "on_policy_p99": e["p99"]}
            score = mse
            if schedules:  # the int8 policy's own search, on its own previous duty
                s_obs, s_act = (a[-SEARCH_TAIL_PERIODS:] for a in
                                search_rollout(lambda o: forward_int(q, spec.ints_from_obs(o)) / PWM_MAX, spec, schedules))
                s_err = np.abs(s_act - search_target)
                entry.update(search_mse=float(np.mean(s_err ** 2)), search_max=float(s_err.max()))
                score += entry["search_mse"]
                visited = np.concatenate([visited, *[s_obs.reshape(-1, spec.n)] * cfg.search_weight])
            history.append({**entry, "score": score, "rows": int(len(obs))})
            if log:
                log(f"QAT round {r}: on-policy duty error mean {e['mean']:.4f} p99 {e['p99']:.4f} (mse {mse:.2e})"
                    + (f", search mse {entry['search_mse']:.2e} max {entry['search_max']:.3f}" if schedules else "")
                    + f", {len(obs)} rows")
            if score < best[0]:
                best = (score, r, fq.to_actor(), q, fq.act_max)
            if r == cfg.rounds:
                break
            obs = np.concatenate([obs, visited])
            if len(obs) > cfg.max_rows:
                keep = np.sort(rng.choice(len(obs) - len(base), cfg.max_rows - len(base), replace=False))
                obs = np.concatenate([obs[:len(base)], obs[len(base):][keep]])
            before, after = fit(fq, obs, actor.act(obs), cfg.epochs, cfg.batch_size, cfg.learning_rate,
                                cfg.seed * 1000 + r)
            history[-1].update(fit_mse_before=before, fit_mse_after=after)
            if cfg.search_clip_points:
                fq.act_max = search_clip_points(fq.to_actor(), spec, obs, target=actor.act(obs))
            if log:
                log(f"QAT round {r}: fitted on {len(obs)} rows, mean squared duty error {before:.2e} -> {after:.2e}")
    finally:
        torch.set_num_threads(threads)
    _, r_best, tuned, q_best, act_max = best  # q_best: quantize(tuned, act_max=...) on calib_obs
    return QATResult(tuned, [np.asarray(m) for m in act_max], q_best, history, r_best, asdict(cfg))


def closed_loop_quality(policy, env_cfg, seed_base: int = SELECT_SEED_BASE, episodes_per_scenario: int = 10) -> dict:
    """``policy`` (obs → duty) driving every scenario of ``env_cfg`` (scenario i, episode k on
    ``seed_base + 100·i + k``): the fraction of steps with the gap within the band, the fraction
    with the leader echoed, the fraction of episodes with a collision, and ``quality`` = the
    first two minus the third (higher is better)."""
    d_safe, band = env_cfg.reward.safety_distance_m, env_cfg.reward.band_m
    steps = in_band = echoed = 0
    hit: set[int] = set()  # the episodes with a collision
    for ep, _, info in rollout_steps(policy, env_cfg, seed_base, episodes_per_scenario):
        steps += 1
        in_band += abs(info["gap_m"] - d_safe) <= band
        echoed += bool(info["leader_visible"])
        if info["collision"]:
            hit.add(ep)
    episodes = len(env_cfg.episode.scenarios) * episodes_per_scenario
    out = {"in_band": in_band / steps, "echoed": echoed / steps, "collisions": len(hit) / episodes}
    return {**out, "quality": out["in_band"] + out["echoed"] - out["collisions"]}


def quantize_with_qat(actor: ActorMLP, spec: ObservationSpec, train_env_cfg, cfg: QATConfig | None = None,
                      log=None) -> tuple[QuantModel, QATResult]:
    """The export's QAT path: calibration rollouts and the clip-point search in the training
    env config; the two fine-tunings of :data:`VARIANTS` from them (:func:`qat_finetune`); and
    the one whose int8 policy drives best in closed loop (:func:`closed_loop_quality` in the
    training world on ``select_episodes`` episodes per scenario, seeds of
    :data:`SELECT_SEED_BASE`): the no-echo fit when it is better by more than
    :data:`SELECT_MARGIN`, else plain distillation. With ``select_episodes`` 0,
    ``cfg`` as given alone. The returned model's digest is the *source* actor's (what was
    trained), its weights the fine-tuned ones.

    Why a closed-loop choice: neither fine-tuning is better for every policy, and what decides
    is the closed loop, not the duty error. Measured on the five default-budget seeds
    (README, "How good int8 is"): the no-echo fit makes one policy's ``absent_then_appearing``
    lossless (15 of 20 validation episodes lost before) and costs two others 35 and 65 points
    of loss there, although it brings their no-echo fixed points nearer float's; the choice
    on these seeds takes it for the first and not for the two."""
    from dataclasses import replace

    from sonarfollow.export.quantize import calibration_observations
    from sonarfollow.export.quantize import search_clip_points

    cfg = cfg or QATConfig()
    _check_inputs(actor, spec, train_env_cfg)  # before any rollout
    if not cfg.select_episodes:
        res = qat_finetune(actor, spec, train_env_cfg, cfg, log=log)
        res.variant = "distil+search" if cfg.search_states else "distil"
    else:
        calib = calibration_observations(actor, train_env_cfg)
        act_max = search_clip_points(actor, spec, calib)  # shared: both start from the same PTQ
        results, quality = {}, {}
        for name in VARIANTS:
            res = qat_finetune(actor, spec, train_env_cfg, replace(cfg, search_states=name != "distil"),
                               calib_obs=calib, act_max=act_max, log=log)
            res.variant = name
            results[name] = res
            quality[name] = closed_loop_quality(int8_policy(res.q), train_env_cfg, SELECT_SEED_BASE,
                                                cfg.select_episodes)
            if log:
                log(f"QAT {name}: closed-loop quality {quality[name]['quality']:.3f} ({quality[name]})")
        gain = quality["distil+search"]["quality"] - quality["distil"]["quality"]
        best = "distil+search" if gain > SELECT_MARGIN else "distil"
        res = results[best]
        res.selection = quality
    res.q.source_digest = actor.digest()
    return res.q, res
