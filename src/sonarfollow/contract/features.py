"""The observation: named input features (unit, range, integer encoding, and how the firmware
computes each), composed from the input groups an env config chooses, and :class:`InputState`,
the machine that computes them from the readings, the same integers as the firmware's
``sf_inputs.c``."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from sonarfollow.contract.board import NO_ECHO, PWM_MAX, max_ticks_for

# -- the observation -------------------------------------------------------------------------------
__all__ = ['FEATURE_GROUPS', 'Feature', 'ObservationSpec', 'InputState']

FEATURE_GROUPS = ("ranges", "prev_duty", "since_echo", "last_range")
"""The input groups an env config may choose (``observation.features``), each defined in
:func:`_group`; each feature kind's Python computation is :meth:`InputState.raw`, its C one
``SF_FEAT_<KIND>`` in ``sf_inputs.h``."""


@dataclass(frozen=True)
class Feature:
    """One observation input.

    The env gives the policy ``raw / raw_max`` (a float in [low, high]); the firmware gives the
    int8 kernel ``raw · gain`` (int16), where ``raw`` is the integer the firmware keeps (ticks, a
    PWM command, a period count). ``gain`` brings every feature's full scale near the range
    features' (``max_ticks``), so one int8 weight scale per neuron serves all its inputs alike.
    """

    name: str
    kind: str
    side: int
    """0 left, 1 right."""
    lag: int
    """Periods back (RANGE only)."""
    unit: str
    raw_max: int
    gain: int
    low: float
    high: float
    doc: str

    @property
    def int_scale(self) -> float:
        """Float observation value of one unit of the firmware's integer input."""
        return 1.0 / (self.raw_max * self.gain)


_SIDES = ("l", "r")


def _group(name: str, history: int, max_ticks: int, memory_periods: int) -> list[Feature]:
    gain = lambda raw_max: max(1, max_ticks // raw_max)  # noqa: E731
    if name == "ranges":
        return [Feature(f"range_{_SIDES[s]}_{k}", "RANGE", s, k, "range / max range", max_ticks, 1, 0.0, 1.0,
                        f"{'left' if s == 0 else 'right'} reading {k} periods ago in ticks / max_ticks; no echo = 1")
                for k in range(history) for s in (0, 1)]
    if name == "prev_duty":
        return [Feature(f"prev_duty_{_SIDES[s]}", "PREV_DUTY", s, 0, "duty", PWM_MAX, gain(PWM_MAX), -1.0, 1.0,
                        f"the {'left' if s == 0 else 'right'} command of the last period (firmware: PWM / 255)")
                for s in (0, 1)]
    if name == "since_echo":
        return [Feature(f"since_echo_{_SIDES[s]}", "SINCE_ECHO", s, 0, "periods / saturation", memory_periods,
                        gain(memory_periods), 0.0, 1.0,
                        f"periods since the {'left' if s == 0 else 'right'} module last echoed, saturating "
                        f"at {memory_periods} (also the value before any echo)")
                for s in (0, 1)]
    if name == "last_range":
        return [Feature(f"last_range_{_SIDES[s]}", "LAST_RANGE", s, 0, "range / max range", max_ticks, 1, 0.0, 1.0,
                        f"the {'left' if s == 0 else 'right'} module's last echo in ticks / max_ticks, held "
                        "through missing echoes; 1 before any echo")
                for s in (0, 1)]
    raise ValueError(f"unknown observation group {name!r}")


@dataclass(frozen=True)
class ObservationSpec:
    features: tuple[Feature, ...]
    history: int
    max_ticks: int
    memory_periods: int
    groups: tuple[str, ...] = field(default=())

    @classmethod
    def from_env(cls, env_cfg) -> "ObservationSpec":
        oc = env_cfg.observation
        max_ticks = max_ticks_for(env_cfg.sonar.max_range_m, env_cfg.sonar.us_per_cm, env_cfg.sonar.echo_tick_us)
        feats = [f for g in oc.features for f in _group(g, oc.history, max_ticks, oc.echo_memory_periods)]
        return cls(tuple(feats), oc.history, max_ticks, oc.echo_memory_periods, tuple(oc.features))

    @property
    def n(self) -> int:
        return len(self.features)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.features]

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no observation feature {name!r}; the observation has {self.names}") from None

    def has(self, name: str) -> bool:
        return name in self.names

    @property
    def low(self) -> np.ndarray:
        return np.array([f.low for f in self.features], np.float32)

    @property
    def high(self) -> np.ndarray:
        return np.array([f.high for f in self.features], np.float32)

    def int_scales(self) -> np.ndarray:
        """Per feature, the float value of one unit of the firmware's integer input."""
        return np.array([f.int_scale for f in self.features])

    def int_max(self) -> np.ndarray:
        """Per feature, the largest magnitude of the firmware's integer input."""
        return np.array([f.raw_max * f.gain for f in self.features], np.int64)

    def ints_from_obs(self, obs: np.ndarray) -> np.ndarray:
        """The firmware's integer inputs for env observations (exact for the env's values:
        ``rint(obs · raw_max) · gain``)."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if obs.shape[1] != self.n:
            raise ValueError(f"observation has {obs.shape[1]} values; this observation spec has {self.n} ({self.names})")
        raw_max = np.array([f.raw_max for f in self.features], np.float64)
        gain = np.array([f.gain for f in self.features], np.int64)
        return np.rint(obs * raw_max).astype(np.int64) * gain

    def signature(self) -> str:
        """A short hash of the layout (names, scales): a policy header and the firmware agree on it."""
        text = ";".join(f"{f.name}:{f.raw_max}:{f.gain}" for f in self.features)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    def random_observations(self, n: int, seed: int) -> np.ndarray:
        """Observations the env could produce, uniformly over each feature's integer range
        (ticks past the range read as no echo, as the firmware does)."""
        rng = np.random.default_rng(seed)
        out = np.empty((n, self.n), np.float32)
        for j, f in enumerate(self.features):
            if f.kind in ("RANGE", "LAST_RANGE"):
                t = rng.integers(0, f.raw_max + 200, size=n)
                t = np.where((t == 0) | (t >= f.raw_max), f.raw_max, t)
                out[:, j] = t / f.raw_max
            elif f.kind == "PREV_DUTY":
                out[:, j] = rng.integers(-f.raw_max, f.raw_max + 1, size=n) / f.raw_max
            else:
                out[:, j] = rng.integers(0, f.raw_max + 1, size=n) / f.raw_max
        return out

    def random_ints(self, n: int, seed: int) -> np.ndarray:
        """Integer inputs over the firmware's whole range of every feature."""
        return self.ints_from_obs(self.random_observations(n, seed))

    def extreme_ints(self) -> np.ndarray:
        """Two rows: every feature at its most negative, and at its largest integer value."""
        lo = np.array([-f.raw_max * f.gain if f.kind == "PREV_DUTY" else 0 for f in self.features], np.int64)
        return np.stack([lo, self.int_max()])

    def table(self) -> str:
        """The observation as a Markdown table (README, env docstring)."""
        rows = ["| index | name | value | range | firmware integer |", "|---|---|---|---|---|"]
        for i, f in enumerate(self.features):
            rows.append(f"| {i} | `{f.name}` | {f.doc} | [{f.low:g}, {f.high:g}] | raw ≤ {f.raw_max} × {f.gain} |")
        return "\n".join(rows)


class InputState:
    """What the firmware remembers between periods, and the observation built from it.

    The same integer state machine as ``sf_inputs.c``: reading history (newest first; no echo
    = ``max_ticks``; the first reading pair after a reset fills the whole history), periods
    since each module last echoed (saturating; saturated before any echo), each module's last
    echo (``max_ticks`` before any), and the previous command.
    """

    _SOURCES = {"RANGE": 0, "PREV_DUTY": 1, "SINCE_ECHO": 2, "LAST_RANGE": 3}
    """Where :meth:`observation` reads a feature of each kind: hist, prev, since, last."""

    def __init__(self, spec: ObservationSpec):
        self.spec = spec
        # observation()'s plan: per feature (source, index, divisor) — raw(f) / raw_max, and the
        # previous duty itself (x / 1.0 is x, bit for bit)
        plan = []
        for f in spec.features:
            if f.kind not in self._SOURCES:
                raise ValueError(f"feature {f.name}: unknown kind {f.kind}")
            src = self._SOURCES[f.kind]
            plan.append((src, 2 * f.lag + f.side if src == 0 else f.side, 1.0 if src == 1 else f.raw_max))
        self._plan = tuple(plan)
        self.reset()

    def reset(self) -> None:
        mt = self.spec.max_ticks
        self.hist: list[int] = [mt] * (2 * self.spec.history)
        self.since = [self.spec.memory_periods] * 2
        self.last = [mt, mt]
        self.prev = (0.0, 0.0)
        self.primed = False

    def push(self, ticks: tuple[int, int]) -> None:
        """One period's readings (ticks, ``NO_ECHO`` = 0)."""
        mt = self.spec.max_ticks
        pair = [t if NO_ECHO < t <= mt else mt for t in ticks]
        if not self.primed:
            self.hist = pair * self.spec.history
            self.primed = True
        else:
            self.hist = pair + self.hist[:-2]
        for s in (0, 1):
            if NO_ECHO < ticks[s] <= mt:
                self.since[s], self.last[s] = 0, ticks[s]
            else:
                self.since[s] = min(self.since[s] + 1, self.spec.memory_periods)

    def set_prev(self, duty_l: float, duty_r: float) -> None:
        self.prev = (duty_l, duty_r)

    def raw(self, f: Feature) -> float:
        """The feature's raw value (an integer, but for the float env's previous duty)."""
        if f.kind == "RANGE":
            return self.hist[2 * f.lag + f.side]
        if f.kind == "PREV_DUTY":
            return self.prev[f.side] * f.raw_max
        if f.kind == "SINCE_ECHO":
            return self.since[f.side]
        if f.kind == "LAST_RANGE":
            return self.last[f.side]
        raise ValueError(f"feature {f.name}: unknown kind {f.kind}")

    def firmware_inputs(self, prev_pwm: tuple[int, int]) -> np.ndarray:
        """The int16 inputs the firmware gives the kernel, with its previous PWM command."""
        out = []
        for f in self.spec.features:
            raw = prev_pwm[f.side] if f.kind == "PREV_DUTY" else self.raw(f)
            out.append(int(raw) * f.gain)
        return np.array([out], dtype=np.int64)

    def observation(self) -> np.ndarray:
        """The float observation: each feature's :meth:`raw` value / its ``raw_max``, the
        previous duty as it is (``observation_reference`` spelt out; a test holds them equal)."""
        src = (self.hist, self.prev, self.since, self.last)
        return np.array([src[k][i] / d for k, i, d in self._plan], dtype=np.float32)

    def observation_reference(self) -> np.ndarray:
        vals = []
        for f in self.spec.features:
            vals.append(self.prev[f.side] if f.kind == "PREV_DUTY" else self.raw(f) / f.raw_max)
        return np.array(vals, dtype=np.float32)
