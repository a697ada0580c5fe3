"""The observation: named input features (unit, range, integer encoding, and how the firmware
computes each), composed from the input groups an env config chooses, and :class:`InputState`,
the machine that computes them from the readings, the same integers as the firmware's
``sf_inputs.c``."""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field

import numpy as np

from sonarfollow.contract.board import NO_ECHO, PWM_MAX, max_ticks_for

# -- the observation -------------------------------------------------------------------------------
__all__ = ['FEATURE_GROUPS', 'KINDS', 'SOURCES', 'Term', 'FeatureKind', 'Feature', 'ObservationSpec', 'InputState',
           'register']

SOURCES = ("hist", "prev", "since", "last")
"""What :class:`InputState` keeps, in the order the compiled core reads them: the reading history
(ticks, newest pair first), the previous command (the env: duty; the firmware: PWM), periods
since each module echoed, each module's last echo (ticks)."""
_C_SOURCE = {"hist": "(st)->hist", "prev": "(prev)", "since": "(st)->since", "last": "(st)->last"}
_SIDES = ("l", "r")


@dataclass(frozen=True)
class Term:
    """``coef · source[lag_coef · lag + side_coef · side + offset]``: one state entry a feature reads."""

    source: str
    lag_coef: int = 0
    side_coef: int = 1
    offset: int = 0
    coef: int = 1

    def index(self, side: int, lag: int) -> int:
        return self.lag_coef * lag + self.side_coef * side + self.offset

    def c_index(self) -> str:
        parts = [f"{self.lag_coef}u * (lag)" if self.lag_coef else "", "(side)" if self.side_coef == 1 else
                 (f"{self.side_coef}u * (side)" if self.side_coef else ""), f"{self.offset}u" if self.offset else ""]
        return " + ".join(x for x in parts if x) or "0u"


@dataclass(frozen=True)
class FeatureKind:
    """One kind of observation input, everything about it in one place: the state it reads (as
    :class:`Term` s, a sum), its scale and range, how its instances are named, and its docs.
    From it come the env's float value (``Σ coef · state / raw_max``), the firmware's integer
    (``Σ coef · state · gain``), the compiled core's input plan and the firmware's C macro
    ``SF_FEAT_<name>`` (``generated/sf_features.h``, by :mod:`sonarfollow.codegen`).

    ``scale``: what ``raw_max`` is — ``ticks`` (the sonar's max ticks), ``duty`` (the PWM
    full scale; such a kind reads only ``prev``, which the env keeps as a duty) or ``memory``
    (``observation.echo_memory_periods``). ``sample``: how :meth:`ObservationSpec.random_observations`
    draws it — ``ticks`` (readings, no echo = max), ``signed`` or ``count``."""

    name: str
    group: str
    terms: tuple[Term, ...]
    scale: str
    low: float
    high: float
    unit: str
    doc: str
    """With ``{side}`` (left/right), ``{lag}`` and ``{memory}`` filled in per instance."""
    instance: str
    """The instance's name, with ``{s}`` (l/r) and ``{lag}``."""
    sample: str = "count"
    per_lag: bool = False
    """One instance per history lag (``observation.history``), newest first."""
    sides: tuple[int, ...] = (0, 1)

    def __post_init__(self):
        if not self.terms or any(t.source not in SOURCES for t in self.terms):
            raise ValueError(f"feature kind {self.name}: terms read {[t.source for t in self.terms]}; sources are {SOURCES}")
        if self.scale not in ("ticks", "duty", "memory") or self.sample not in ("ticks", "signed", "count"):
            raise ValueError(f"feature kind {self.name}: scale {self.scale!r} / sample {self.sample!r}")
        if (self.scale == "duty") != all(t.source == "prev" for t in self.terms) or (
                self.scale != "duty" and any(t.source == "prev" for t in self.terms)):
            raise ValueError(f"feature kind {self.name}: the previous command is read alone, on the duty scale")

    def raw_max(self, max_ticks: int, memory_periods: int) -> int:
        return {"ticks": max_ticks, "duty": PWM_MAX, "memory": memory_periods}[self.scale]

    def c_macro(self) -> str:
        """``SF_FEAT_<name>(st, prev, side, lag, raw_max, gain)``: the int16 input from the
        firmware's state (``sf_inputs_t *st``) and previous PWM command (``prev[2]``)."""
        parts = []
        for t in self.terms:
            read = f"(int16_t){_C_SOURCE[t.source]}[{t.c_index()}]"
            parts.append(read if t.coef == 1 else f"(int16_t)({t.coef}) * {read}")
        value = " + ".join(parts)
        return (f"#define SF_FEAT_{self.name}(st, prev, side, lag, raw_max, gain) "
                f"((int16_t)((int16_t)({value}) * (int16_t)(gain)))")


KINDS: dict[str, FeatureKind] = {}
"""Every feature kind, by name; an env config chooses kinds by their ``group``."""


def register(kind: FeatureKind) -> FeatureKind:
    """Add a feature kind (the observation groups an env config may choose grow with it). Called
    in this module, before :data:`FEATURE_GROUPS` is read: the env config's schema takes the
    groups at import."""
    if kind.name in KINDS or any(k.group == kind.group for k in KINDS.values()):
        raise ValueError(f"feature kind {kind.name} / group {kind.group}: already defined")
    KINDS[kind.name] = kind
    return kind


register(FeatureKind("RANGE", "ranges", (Term("hist", lag_coef=2),), "ticks", 0.0, 1.0, "range / max range",
                     "{side} reading {lag} periods ago in ticks / max_ticks; no echo = 1", "range_{s}_{lag}",
                     sample="ticks", per_lag=True))
register(FeatureKind("PREV_DUTY", "prev_duty", (Term("prev"),), "duty", -1.0, 1.0, "duty",
                     "the {side} command of the last period (firmware: PWM / 255)", "prev_duty_{s}", sample="signed"))
register(FeatureKind("SINCE_ECHO", "since_echo", (Term("since"),), "memory", 0.0, 1.0, "periods / saturation",
                     "periods since the {side} module last echoed, saturating at {memory} (also the value before "
                     "any echo)", "since_echo_{s}"))
register(FeatureKind("LAST_RANGE", "last_range", (Term("last"),), "ticks", 0.0, 1.0, "range / max range",
                     "the {side} module's last echo in ticks / max_ticks, held through missing echoes; 1 before "
                     "any echo", "last_range_{s}", sample="ticks"))


# (a new kind of input: one more register(...) here; `python -m sonarfollow.codegen --write` then
# regenerates the firmware's macros and the docs' table)

FEATURE_GROUPS = tuple(k.group for k in KINDS.values())
"""The input groups an env config may choose (``observation.features``): one per kind."""


@dataclass(frozen=True)
class Feature:
    """One observation input: an instance of a :class:`FeatureKind` (a side, a lag).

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
    """Periods back (per-lag kinds only)."""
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

    @functools.cached_property
    def terms(self) -> tuple[tuple[int, int, float], ...]:
        """(source number, index, coefficient) of each state entry this input sums."""
        # the coefficient as a float: the sum is then the compiled core's doubles, signed zeros too
        # (−1 · 0 is −0.0 there, and 0 as Python ints)
        return tuple((SOURCES.index(t.source), t.index(self.side, self.lag), float(t.coef))
                     for t in KINDS[self.kind].terms)


def _group(name: str, history: int, max_ticks: int, memory_periods: int) -> list[Feature]:
    kind = next((k for k in KINDS.values() if k.group == name), None)
    if kind is None:
        raise ValueError(f"unknown observation group {name!r}")
    raw_max = kind.raw_max(max_ticks, memory_periods)
    gain = max(1, max_ticks // raw_max)
    return [Feature(kind.instance.format(s=_SIDES[s], lag=k), kind.name, s, k, kind.unit, raw_max, gain, kind.low,
                    kind.high, kind.doc.format(side="left" if s == 0 else "right", lag=k, memory=memory_periods))
            for k in (range(history) if kind.per_lag else [0]) for s in kind.sides]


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
        """A short hash of the layout (names, scales, what each input reads): a policy header and
        the firmware agree on it."""
        text = ";".join(f"{f.name}:{f.raw_max}:{f.gain}:{KINDS[f.kind].scale}:{f.terms}" for f in self.features)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    def random_observations(self, n: int, seed: int) -> np.ndarray:
        """Observations the env could produce, uniformly over each feature's integer range
        (ticks past the range read as no echo, as the firmware does)."""
        rng = np.random.default_rng(seed)
        out = np.empty((n, self.n), np.float32)
        for j, f in enumerate(self.features):
            sample = KINDS[f.kind].sample
            if sample == "ticks":
                t = rng.integers(0, f.raw_max + 200, size=n)
                t = np.where((t == 0) | (t >= f.raw_max), f.raw_max, t)
                out[:, j] = t / f.raw_max
            elif sample == "signed":
                out[:, j] = rng.integers(-f.raw_max, f.raw_max + 1, size=n) / f.raw_max
            else:
                out[:, j] = rng.integers(0, f.raw_max + 1, size=n) / f.raw_max
        return out

    def random_ints(self, n: int, seed: int) -> np.ndarray:
        """Integer inputs over the firmware's whole range of every feature."""
        return self.ints_from_obs(self.random_observations(n, seed))

    def extreme_ints(self) -> np.ndarray:
        """Two rows: every feature at its most negative, and at its largest integer value."""
        lo = np.array([-f.raw_max * f.gain if f.low < 0 else 0 for f in self.features], np.int64)
        return np.stack([lo, self.int_max()])

    def table(self) -> str:
        """The observation as a Markdown table (README, env docstring)."""
        rows = ["| index | name | value | range | firmware integer |", "|---|---|---|---|---|"]
        for i, f in enumerate(self.features):
            rows.append(f"| {i} | `{f.name}` | {f.doc} | [{f.low:g}, {f.high:g}] | raw ≤ {f.raw_max} × {f.gain} |")
        return "\n".join(rows)


def _terms_sum(src: tuple, terms: tuple) -> float:
    """Σ coef · source[index], from the first term (not from 0: a previous duty of −0.0 stays
    −0.0), left to right — as the compiled core's ``write_obs`` sums them."""
    k, i, c = terms[0]
    acc = c * src[k][i]
    for k, i, c in terms[1:]:
        acc = acc + c * src[k][i]
    return acc


class InputState:
    """What the firmware remembers between periods, and the observation built from it.

    The same integer state machine as ``sf_inputs.c``: reading history (newest first; no echo
    = ``max_ticks``; the first reading pair after a reset fills the whole history), periods
    since each module last echoed (saturating; saturated before any echo), each module's last
    echo (``max_ticks`` before any), and the previous command.
    """

    def __init__(self, spec: ObservationSpec):
        self.spec = spec
        # observation()'s plan: per feature (divisor, its terms (source, index, coef)) — the sum
        # over the terms / raw_max, and the previous duty itself (x / 1.0 is x, bit for bit)
        plan = []
        for f in spec.features:
            if f.kind not in KINDS:
                raise ValueError(f"feature {f.name}: unknown kind {f.kind}")
            plan.append((1.0 if KINDS[f.kind].scale == "duty" else float(f.raw_max), f.terms))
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

    def _sum(self, f: Feature, prev) -> float:
        return _terms_sum((self.hist, prev, self.since, self.last), f.terms)

    def raw(self, f: Feature) -> float:
        """The feature's raw value (an integer, but for the float env's previous duty)."""
        if f.kind not in KINDS:
            raise ValueError(f"feature {f.name}: unknown kind {f.kind}")
        value = self._sum(f, self.prev)
        return value * f.raw_max if KINDS[f.kind].scale == "duty" else value

    def firmware_inputs(self, prev_pwm: tuple[int, int]) -> np.ndarray:
        """The int16 inputs the firmware gives the kernel, with its previous PWM command."""
        return np.array([[int(self._sum(f, prev_pwm)) * f.gain for f in self.spec.features]], dtype=np.int64)

    # (the integer range of a many-term kind: ObservationSpec.int_max bounds |value| by raw_max·gain,
    # which a kind's low/high in [-1, 1] promise; the firmware's _Static_assert checks the same)

    def observation(self) -> np.ndarray:
        """The float observation: each feature's sum of its state entries / its ``raw_max``,
        the previous duty as it is (``observation_reference`` spelt out; a test holds them equal)."""
        src = (self.hist, self.prev, self.since, self.last)
        return np.array([(src[t[0][0]][t[0][1]] * t[0][2] if len(t) == 1 else _terms_sum(src, t)) / d
                         for d, t in self._plan], dtype=np.float32)

    def observation_reference(self) -> np.ndarray:
        vals = []
        for f in self.spec.features:
            vals.append(self._sum(f, self.prev) if KINDS[f.kind].scale == "duty" else self.raw(f) / f.raw_max)
        return np.array(vals, dtype=np.float32)
