"""The robot's I/O contract: the one place that says what the Python side and the firmware share.

* the **observation**: a list of named features (unit, range, integer encoding, and how the
  firmware computes it), composed from the input groups an env config chooses
  (``observation.features``), in the spirit of highway-env's observation types;
* the **timing**, tick and PWM scales the env and the firmware agree on;
* the **board** (pins, timers) and the **chip's limits**;
* the **integer S-path parameters**, derived from the S-path and env configs.

Python code reads these objects; the firmware gets them as generated headers
(:func:`render_headers`), committed under ``firmware/sonarfollow/src/generated/`` and checked by
``python -m sonarfollow.contract --check`` (the firmware build runs it and stops on a
difference; ``--write`` regenerates). Adding an observation input is one :class:`Feature` kind
here (its Python computation in :meth:`InputState.raw`) plus its C computation
(``SF_FEAT_<KIND>`` in ``firmware/sonarfollow/src/sf_inputs.h``).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
GENERATED_DIR = ROOT / "firmware" / "sonarfollow" / "src" / "generated"

PWM_MAX = 255
"""Full duty in the firmware's PWM units (8-bit timers): duty = pwm / PWM_MAX."""
NO_ECHO = 0
"""The reading when no echo returns before the timeout."""


# -- the chip ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Chip:
    name: str
    f_cpu_hz: int
    flash_b: int
    """Flash a sketch may use (the bootloader's share taken off)."""
    sram_b: int
    firmware_flash_goal_b: int
    """The project's goal for a whole firmware build (room to spare on the chip)."""
    firmware_sram_goal_b: int
    """Static SRAM goal of a whole build (stack not counted)."""
    policy_flash_budget_b: int
    """Flash the exported model data may take."""
    policy_sram_budget_b: int
    """Inference buffers the model may take (on the stack)."""
    micros_resolution_us: int
    """Resolution of Arduino's micros() at f_cpu (echoes are timed with it)."""
    sram_budget_b: int = 1_536
    """The most SRAM a build may take at its painted high-water mark (static data + the deepest
    stack measured on the simulated chip): 3/4 of the chip, the rest room to spare. A build over
    it is refused (``firmware/tools/size.py`` for the static part, the stack tests for the rest)."""


UNO = Chip("atmega328p", 16_000_000, flash_b=32_256, sram_b=2_048, firmware_flash_goal_b=8_192,
           firmware_sram_goal_b=512, policy_flash_budget_b=8_192, policy_sram_budget_b=256,
           micros_resolution_us=4)


# -- the board -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pin:
    """An Arduino pin number and the AVR port bit behind it (ATmega328P)."""

    arduino: int

    @property
    def port(self) -> str:
        if 0 <= self.arduino <= 7:
            return "D"
        if 8 <= self.arduino <= 13:
            return "B"
        if 14 <= self.arduino <= 19:
            return "C"
        raise ValueError(f"no ATmega328P port for Arduino pin {self.arduino}")

    @property
    def bit(self) -> int:
        return self.arduino - {"D": 0, "B": 8, "C": 14}[self.port]

    @property
    def pcint(self) -> int:
        """The pin-change interrupt group of the pin's port (PCINT0_vect: B, 1: C, 2: D)."""
        return {"B": 0, "C": 1, "D": 2}[self.port]


DRIVES = ("dir_pwm", "fwd_rev_en")
"""Motor driver kinds: ``dir_pwm``, one direction pin and one PWM pin per channel (a separate
DIR+PWM driver); ``fwd_rev_en``, a forward and a reverse pin per channel, one PWM pin per channel
and one enable for every bridge MOSFET (Seeed's Hercules controller, as its library drives it)."""

PWM_OUTPUTS = {1: {9: "OCR1A", 10: "OCR1B"}, 2: {11: "OCR2A", 3: "OCR2B"}}
"""Per timer, the Arduino pins its compare outputs drive and the register behind each."""

BOOTLOADER_NOTE = {
    "optiboot": "Optiboot (the Uno's), 115200 baud, 512 B; reset by the USB-serial chip's DTR",
    "atmegaboot": "ATmegaBOOT (Duemilanove / Pro 5 V 16 MHz w/ ATmega328), 57600 baud, 2 KB; "
                  "reset by an FTDI adapter's DTR through 100 nF",
}


@dataclass(frozen=True)
class Board:
    """A controller board and how the robot is wired to it (ATmega328P at 16 MHz)."""

    name: str
    description: str
    trig: tuple[Pin, Pin]
    """Trigger pins of the (left, right) sonar."""
    echo: tuple[Pin, Pin]
    """Echo pins of the (left, right) sonar; on one port, so one pin-change vector serves both."""
    drive: str
    """Motor driver kind, one of :data:`DRIVES`."""
    pwm: tuple[Pin, Pin]
    """PWM pins of the (left, right) channel: compare outputs of ``pwm_timer``."""
    pwm_timer: int
    """1: 16-bit Timer1, phase-and-frequency-correct PWM with TOP = ICR1 at ``pwm_hz`` (Seeed's
    seeed_pwm); 2: 8-bit Timer2, phase-correct PWM at clk/64 (Arduino's 490 Hz)."""
    pwm_hz: int
    duty_cap_pct: int
    """Largest duty the firmware puts out, in % of the timer's TOP (a bootstrapped gate driver
    needs off-time: Seeed's library stops at 99)."""
    cycle_timer: int
    """The timer the firmware counts CPU cycles on (telemetry): 1 (16-bit, clk/1) or 2 (8-bit,
    clk/8 with an overflow count, resolution 8 cycles); never the PWM timer."""
    dir: tuple[Pin, Pin] | None = None
    """``dir_pwm``: direction pin of the (left, right) channel (high = reverse)."""
    fwd: tuple[Pin, Pin] | None = None
    """``fwd_rev_en``: forward pin of the (left, right) channel."""
    rev: tuple[Pin, Pin] | None = None
    """``fwd_rev_en``: reverse pin of the (left, right) channel."""
    enable: Pin | None = None
    """``fwd_rev_en``: the enable of every bridge MOSFET (high = on)."""
    bootloader: str = "optiboot"
    """The serial bootloader the board ships with, a key of :data:`BOOTLOADER_NOTE`."""
    upload_baud: int = 115_200
    sketch_flash_b: int = 32_256
    """Flash a sketch may take: the chip's 32 KB minus the bootloader."""

    @property
    def flash_budget_b(self) -> int:
        """The most flash a build may take on this board: its own limit with 10 % headroom,
        rounded down to 100 B (Uno 32,256 → 29,000 B; Hercules 30,720 → 27,600 B). A build
        over it is refused (``firmware/tools/size.py``)."""
        return self.sketch_flash_b * 9 // 10 // 100 * 100

    @property
    def pwm_top(self) -> int:
        """The PWM timer's TOP: full duty in compare-register counts."""
        if self.pwm_timer == 2:
            return PWM_MAX
        return UNO.f_cpu_hz // (2 * self.pwm_hz)

    @property
    def pwm_cap_top(self) -> int:
        """Compare-register counts at the command ``PWM_MAX`` (the duty cap)."""
        return self.pwm_top * self.duty_cap_pct // 100

    @property
    def pwm_registers(self) -> tuple[str, str]:
        """Timer compare registers behind ``pwm`` (what the simavr harness reads back)."""
        return tuple(PWM_OUTPUTS[self.pwm_timer][p.arduino] for p in self.pwm)

    def compare_value(self, pwm: int) -> int:
        """The compare-register value for a command magnitude in [0, PWM_MAX] (as sf_motor.c:
        rounded, integer)."""
        return (pwm * self.pwm_cap_top + PWM_MAX // 2) // PWM_MAX

    def command_of(self, compare: int) -> int:
        """The command magnitude a compare-register value came from (as the harness reads it)."""
        return (compare * PWM_MAX + self.pwm_cap_top // 2) // self.pwm_cap_top

    def motor_pins(self) -> list[Pin]:
        if self.drive == "dir_pwm":
            return [*(self.dir or ()), *self.pwm]
        return [*(self.fwd or ()), *(self.rev or ()), *self.pwm, *((self.enable,) if self.enable else ())]

    def check(self) -> None:
        """Raise ValueError naming what the wiring or the timers get wrong."""
        where = f"board {self.name}"
        if self.drive not in DRIVES:
            raise ValueError(f"{where}: drive {self.drive!r} is not one of {DRIVES}")
        if self.drive == "dir_pwm" and (self.dir is None or self.fwd or self.rev or self.enable):
            raise ValueError(f"{where}: a dir_pwm driver takes dir pins only (no fwd/rev/enable)")
        if self.drive == "fwd_rev_en" and (self.fwd is None or self.rev is None or self.enable is None or self.dir):
            raise ValueError(f"{where}: a fwd_rev_en driver takes fwd, rev and enable pins (no dir)")
        pins = [p.arduino for p in (*self.trig, *self.echo, *self.motor_pins())]
        if len(set(pins)) != len(pins):
            raise ValueError(f"{where}: a pin is used twice: {pins}")
        if {0, 1} & set(pins):
            raise ValueError(f"{where}: pins 0 and 1 are the serial line (telemetry, bootloader)")
        if self.echo[0].port != self.echo[1].port:
            raise ValueError(f"{where}: echo pins {self.echo[0].arduino} and {self.echo[1].arduino} are on "
                             "different ports: they must share one pin-change interrupt")
        if self.pwm_timer not in PWM_OUTPUTS:
            raise ValueError(f"{where}: pwm_timer {self.pwm_timer} is not one of {sorted(PWM_OUTPUTS)}")
        for p in self.pwm:
            if p.arduino not in PWM_OUTPUTS[self.pwm_timer]:
                raise ValueError(f"{where}: PWM pin {p.arduino} is not a Timer{self.pwm_timer} output "
                                 f"(those are {sorted(PWM_OUTPUTS[self.pwm_timer])})")
        if self.cycle_timer not in (1, 2) or self.cycle_timer == self.pwm_timer:
            raise ValueError(f"{where}: cycle_timer {self.cycle_timer} must be 1 or 2 and not the PWM timer")
        if not 50 <= self.duty_cap_pct <= 100:
            raise ValueError(f"{where}: duty_cap_pct {self.duty_cap_pct} outside [50, 100]")
        if self.pwm_timer == 2 and self.duty_cap_pct != 100:
            raise ValueError(f"{where}: an 8-bit PWM timer puts out the command as it is (duty cap 100 only)")
        if self.pwm_timer == 1 and not PWM_MAX <= self.pwm_top <= 0xFFFF:
            raise ValueError(f"{where}: pwm_hz {self.pwm_hz} gives TOP {self.pwm_top}, outside "
                             f"[{PWM_MAX}, 65535] at clk/1 (fewer counts than commands)")
        if self.bootloader not in BOOTLOADER_NOTE:
            raise ValueError(f"{where}: bootloader {self.bootloader!r} is not one of {sorted(BOOTLOADER_NOTE)}")
        if any(self.command_of(self.compare_value(v)) != v for v in range(PWM_MAX + 1)):
            raise ValueError(f"{where}: the duty cap leaves fewer compare counts than commands")


BOARDS = {
    "uno": Board(
        "uno", "Arduino Uno, sonars on D4-D7 as in the source's bench, a DIR+PWM motor driver",
        trig=(Pin(4), Pin(6)), echo=(Pin(5), Pin(7)), drive="dir_pwm", dir=(Pin(8), Pin(12)),
        pwm=(Pin(3), Pin(11)), pwm_timer=2, pwm_hz=490, duty_cap_pct=100, cycle_timer=1),
    "hercules": Board(
        "hercules", "Seeed Hercules dual 15 A controller (the source's robot): motors as Seeed's "
        "Hercules_Motor_Driver drives them, sonars on free pins (trig A0/A1, echo D2/D3)",
        trig=(Pin(14), Pin(15)), echo=(Pin(2), Pin(3)), drive="fwd_rev_en",
        fwd=(Pin(4), Pin(7)), rev=(Pin(5), Pin(8)), enable=Pin(6), pwm=(Pin(9), Pin(10)),
        pwm_timer=1, pwm_hz=10_000, duty_cap_pct=99, cycle_timer=2,
        bootloader="atmegaboot", upload_baud=57_600, sketch_flash_b=30_720),
}
DEFAULT_BOARD = "uno"
for _b in BOARDS.values():
    _b.check()


def board(name: str) -> Board:
    try:
        return BOARDS[name]
    except KeyError:
        raise ValueError(f"unknown board {name!r}; the contract has {sorted(BOARDS)}") from None


AVR_REGISTERS = {"OCR1A": 0x88, "OCR1B": 0x8A, "ICR1": 0x86, "OCR2A": 0xB3, "OCR2B": 0xB4,
                 "PORTB": 0x25, "PORTC": 0x28, "PORTD": 0x2B}
"""Data-space addresses of the registers the harness reads (ATmega328P datasheet; a 16-bit
register's low byte, its high byte next)."""


# -- timing and scales ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Timing:
    control_period_ms: int
    second_sonar_ms: int
    """The right module fires this long after the left one (half a period)."""
    echo_tick_us: int
    us_per_cm: float
    max_ticks: int
    """Ticks of an echo at the sonar's maximum range; longer reads as no echo."""

    @property
    def control_period_s(self) -> float:
        return self.control_period_ms / 1000.0

    @classmethod
    def from_env(cls, env_cfg, chip: Chip = UNO) -> "Timing":
        t, s = env_cfg.timing, env_cfg.sonar
        period_ms = t.control_period_s * 1000.0
        if abs(period_ms - round(period_ms)) > 1e-9:
            raise ValueError(f"timing.control_period_s {t.control_period_s} is not a whole number of ms "
                             "(the firmware schedules in ms)")
        if round(period_ms) % 2:
            raise ValueError("timing.control_period_s must be an even number of ms (the right sonar fires at half)")
        if s.echo_tick_us != chip.micros_resolution_us:
            raise ValueError(f"sonar.echo_tick_us {s.echo_tick_us} must be micros()'s resolution on the "
                             f"{chip.name} ({chip.micros_resolution_us} µs): the firmware times echoes with it")
        return cls(int(round(period_ms)), int(round(period_ms)) // 2, s.echo_tick_us, s.us_per_cm,
                   max_ticks_for(s.max_range_m, s.us_per_cm, s.echo_tick_us))


def max_ticks_for(max_range_m: float, us_per_cm: float, tick_us: int) -> int:
    """Ticks of an echo from ``max_range_m`` at the firmware's nominal µs/cm."""
    return int(max_range_m * 100.0 * us_per_cm / tick_us)


# -- the observation -------------------------------------------------------------------------------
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


# -- integer S-path parameters -------------------------------------------------------------------------
SPATH_SUB = 4
"""The integer S-path triangulates in 1/4 mm (squares of 4 m ranges fit int32)."""


def spath_params(env_cfg, sp_cfg) -> dict[str, tuple[int, str]]:
    """The integer S-path controller's constants: name → (value, where it comes from)."""
    from sonarfollow.envs.motor import DCMotor
    from sonarfollow.envs.robot import G

    timing = Timing.from_env(env_cfg)
    rc, motor = env_cfg.robot, DCMotor.from_config(env_cfg.motor)
    mm = lambda x: int(round(x * 1000.0))  # noqa: E731
    q10 = lambda x: int(round(x * 1024.0))  # noqa: E731
    fx, fy = sp_cfg.search_point_m
    pwm_per_rad_s = PWM_MAX * motor.emf_per_wheel_rad_s / motor.battery_v
    tau_roll = rc.mu_rolling * rc.mass_kg * G * rc.wheel_radius_m / 2
    pwm_roll = PWM_MAX * motor.resistance_ohm * tau_roll / motor.torque_per_amp / motor.battery_v
    half_cone = math.radians(env_cfg.sonar.cone_deg / 2 + sp_cfg.bearing_margin_deg)
    single = math.radians(sp_cfg.single_echo_bearing_deg)
    p = {
        "BASELINE_MM": (mm(env_cfg.sonar.baseline_m), "sonar.baseline_m"),
        "SAFETY_MM": (mm(sp_cfg.safety_distance(env_cfg)), "reward.safety_distance_m (d_safe)"),
        "SPEED_GAIN_Q8": (int(round(sp_cfg.speed_gain_per_s * 256)), "speed_gain_per_s * 256"),
        "VMAX_MM_S": (mm(sp_cfg.max_speed_m_s), "max_speed_m_s"),
        "WMAX_MRAD_S": (mm(sp_cfg.max_yaw_rate_rad_s), "max_yaw_rate_rad_s"),
        "TAN_HALF_CONE_Q10": (q10(math.tan(half_cone)), "tan(sonar.cone_deg/2 + bearing_margin_deg) * 1024"),
        "SINGLE_COS_Q10": (q10(math.cos(single)), "cos(single_echo_bearing_deg) * 1024"),
        "SINGLE_SIN_Q10": (q10(math.sin(single)), "sin(single_echo_bearing_deg) * 1024"),
        "HOLD_PERIODS": (int(round(sp_cfg.hold_s / timing.control_period_s)), "hold_s / control period"),
        "SEARCH_X_MM": (mm(fx), "search_point_m[0]"),
        "SEARCH_Y_MM": (mm(fy), "search_point_m[1]"),
        "SEARCH_K_MM": (mm(sp_cfg.path_gain * math.hypot(fx, fy)), "path_gain * hypot(search_point_m)"),
        "SEARCH_V_MM_S": (mm(sp_cfg.search_speed(env_cfg)), "search_speed_m_s"),
        "PERIOD_MS": (timing.control_period_ms, "timing.control_period_s"),
        "HALF_TRACK_MM": (mm(rc.half_track_m), "robot.half_track_m"),
        "WHEEL_R_MM": (mm(rc.wheel_radius_m), "robot.wheel_radius_m"),
        "PWM_PER_RAD_S_Q8": (int(round(pwm_per_rad_s * 256)), "255 * G * k_e / V_batt * 256 (motor inverse)"),
        "PWM_ROLL": (int(round(pwm_roll)), "255 * R * tau_roll / (eta G k_t) / V_batt (rolling feed-forward)"),
        "SUB": (SPATH_SUB, "triangulation unit: 1/SUB mm"),
        "TICK_UM": (int(round(timing.echo_tick_us / timing.us_per_cm * 10 * 1000)), "mm per tick * 1000"),
    }
    if p["SEARCH_V_MM_S"][0] * p["PERIOD_MS"][0] >= 32768:
        raise ValueError("search_speed_m_s * control period too large for the integer S-path's Q16 step")
    return p


# -- generated headers ---------------------------------------------------------------------------------
def _banner(sources: list[Path], what: str) -> list[str]:
    """First lines of a generated header: what made it, from which configs (with their hash)."""
    h = hashlib.sha256()
    for s in sources:
        h.update(s.read_bytes())
    names = ", ".join(["sonarfollow/contract.py", *(str(s.relative_to(ROOT)) for s in sources)])
    digest = f" (configs sha256 {h.hexdigest()[:16]})" if sources else ""
    return [f"/* GENERATED by sonarfollow.contract from {names}{digest} -- do not edit;",
            "   regenerate with: python -m sonarfollow.contract --write",
            f"   {what} */"]


def render_contract_header(env_cfg, chip: Chip = UNO, sources: list[Path] | None = None) -> str:
    t = Timing.from_env(env_cfg, chip)
    lines = _banner(sources or [], "timing, scales and the chip the firmware shares with the env")
    lines += ["#ifndef SF_CONTRACT_H", "#define SF_CONTRACT_H", "",
              "/* ---- timing and scales (configs/env: timing, sonar) */",
              f"#define SF_CONTROL_PERIOD_MS {t.control_period_ms}u",
              f"#define SF_SECOND_SONAR_MS {t.second_sonar_ms}u",
              f"#define SF_ECHO_TICK_US {t.echo_tick_us}u",
              f"#define SF_MAX_TICKS {t.max_ticks}u",
              f"#define SF_NO_ECHO {NO_ECHO}u",
              f"#define SF_PWM_MAX {PWM_MAX}",
              "", f"/* ---- the chip: {chip.name} */",
              f"#define SF_F_CPU_HZ {chip.f_cpu_hz}UL",
              f"#define SF_FLASH_LIMIT_B {chip.flash_b}UL",
              f"#define SF_SRAM_LIMIT_B {chip.sram_b}u",
              "", "#endif /* SF_CONTRACT_H */", ""]
    return "\n".join(lines)


def render_board_header(board: Board, sources: list[Path]) -> str:
    """The board's pins, driver kind, timers and echo interrupt as C defines (sf_motor.c,
    sf_sonar.c, sf_app.c and the simavr harness read them)."""
    guard = f"SF_BOARD_{board.name.upper()}_H"
    lines = _banner(sources, f"board '{board.name}': {board.description}")
    lines += [f"#ifndef {guard}", f"#define {guard}", "", f'#define SF_BOARD_NAME "{board.name}"',
              "", "/* Arduino pin numbers, with their AVR port and bit */"]

    def pin(role: str, p: Pin) -> list[str]:
        return [f"#define SF_PIN_{role} {p.arduino}", f"#define SF_PIN_{role}_PORT '{p.port}'",
                f"#define SF_PIN_{role}_BIT {p.bit}",
                f"#define SF_PIN_{role}_PORT_ADDR 0x{AVR_REGISTERS['PORT' + p.port]:02X}"]

    roles = [("TRIG", board.trig), ("ECHO", board.echo), ("PWM", board.pwm)]
    roles += [("DIR", board.dir)] if board.drive == "dir_pwm" else [("FWD", board.fwd), ("REV", board.rev)]
    for role, pins in roles:
        for side, p in zip("LR", pins):
            lines += pin(f"{role}_{side}", p)
    if board.enable is not None:
        lines += pin("EN", board.enable)
    echo = board.echo[0]
    lines += ["", "/* the echoes' pin-change interrupt (both echo pins on one port) */",
              f"#define SF_ECHO_PCINT_VECT PCINT{echo.pcint}_vect",
              f"#define SF_ECHO_PCIE PCIE{echo.pcint}",
              f"#define SF_ECHO_PCMSK PCMSK{echo.pcint}",
              f"#define SF_ECHO_PIN_REG PIN{echo.port}",
              f"#define SF_ECHO_MASK_L 0x{1 << board.echo[0].bit:02X}u",
              f"#define SF_ECHO_MASK_R 0x{1 << board.echo[1].bit:02X}u",
              "", "/* motor driver: SF_DRIVE_DIR_PWM (DIR high = reverse) or SF_DRIVE_FWD_REV_EN",
              "   (forward pin, reverse pin, one enable for all bridge MOSFETs) */",
              "#define SF_DRIVE_DIR_PWM 1", "#define SF_DRIVE_FWD_REV_EN 2",
              f"#define SF_DRIVE SF_DRIVE_{board.drive.upper()}",
              f"/* PWM: Timer{board.pwm_timer} at {board.pwm_hz} Hz, TOP {board.pwm_top}; the command "
              f"{PWM_MAX} gives {board.duty_cap_pct} % duty */",
              f"#define SF_PWM_TIMER {board.pwm_timer}",
              f"#define SF_PWM_HZ {board.pwm_hz}UL",
              f"#define SF_PWM_TOP {board.pwm_top}u",
              f"#define SF_PWM_CAP_TOP {board.pwm_cap_top}u",
              f"#define SF_PWM_REG_BYTES {2 if board.pwm_timer == 1 else 1}"]
    for side, reg in zip("LR", board.pwm_registers):
        lines += [f"#define SF_PWM_REG_{side} {reg}", f"#define SF_PWM_REG_{side}_ADDR 0x{AVR_REGISTERS[reg]:02X}"]
    lines += ["", "/* the timer the firmware counts CPU cycles on (never the PWM timer) */",
              f"#define SF_CYCLE_TIMER {board.cycle_timer}", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def render_spath_header(env_cfg, sp_cfg, sources: list[Path]) -> str:
    lines = _banner(sources, "parameters of the integer S-path controller (sf_spath.c), in integer units")
    lines += ["#ifndef SF_SPATH_PARAMS_H", "#define SF_SPATH_PARAMS_H", "", "#include <stdint.h>", "",
              "/* INT32_C: 32-bit on the AVR (where int is 16 bits) and on the host alike */"]
    for name, (value, src) in spath_params(env_cfg, sp_cfg).items():
        lines.append(f"#define SF_SP_{name} INT32_C({value}) /* {src} */")
    lines += ["", "#endif /* SF_SPATH_PARAMS_H */", ""]
    return "\n".join(lines)


def render_features(spec: ObservationSpec) -> list[str]:
    """The observation as C defines and an X-macro (emitted into each policy header, so a
    firmware build always builds the inputs its policy was trained on)."""
    lines = [f"#define SF_OBS_N {spec.n}", f"#define SF_OBS_HISTORY {spec.history}",
             f"#define SF_OBS_MEMORY_PERIODS {spec.memory_periods}",
             f'#define SF_OBS_SIGNATURE "{spec.signature()}"',
             "/* X(kind, side, lag, raw_max, gain): the inputs in order, see sonarfollow/contract.py */",
             "#define SF_OBS_FEATURES(X) \\"]
    for f in spec.features:
        lines.append(f"    X(SF_FEAT_{f.kind}, {f.side}, {f.lag}, {f.raw_max}, {f.gain}) /* {f.name} */ \\")
    lines.append("    /* end */")
    return lines


def headers() -> dict[Path, str]:
    """Every generated header the firmware shares with Python, from the default configs."""
    from sonarfollow.agents.s_path import DEFAULT_CONFIG as SP_YAML, load_s_path_config
    from sonarfollow.envs.config import DEFAULT_ENV_CONFIG, load_env_config

    env_cfg = load_env_config()
    out = {GENERATED_DIR / "sf_contract.h": render_contract_header(env_cfg, sources=[DEFAULT_ENV_CONFIG]),
           GENERATED_DIR / "sf_spath_params.h": render_spath_header(env_cfg, load_s_path_config(),
                                                                    [DEFAULT_ENV_CONFIG, SP_YAML])}
    for name, board in BOARDS.items():
        out[GENERATED_DIR / f"sf_board_{name}.h"] = render_board_header(board, [])
    return out


def check() -> list[str]:
    """Generated headers that differ from what is committed (empty: all in sync)."""
    return [_shown(p) for p, text in headers().items() if not p.is_file() or p.read_text() != text]


def _shown(p: Path) -> str:
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def write() -> list[Path]:
    out = []
    for p, text in headers().items():
        if not p.is_file() or p.read_text() != text:
            tmp = p.with_name(f".{p.name}.tmp")
            tmp.write_text(text)
            tmp.replace(p)
            out.append(p)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sonarfollow.contract", description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a generated header differs from the contract")
    ap.add_argument("--write", action="store_true", help="regenerate the headers")
    args = ap.parse_args(argv)
    if args.write:
        for p in write():
            print(f"wrote {_shown(p)}")
        return 0
    stale = check()
    if stale:
        print("generated firmware headers differ from sonarfollow/contract.py and the configs: "
              + ", ".join(stale) + "\nregenerate with: python -m sonarfollow.contract --write", file=sys.stderr)
        return 1
    print("generated firmware headers in sync with the contract")
    return 0


if __name__ == "__main__":
    sys.exit(main())
