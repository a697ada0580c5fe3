"""The chip, the boards (pins, timers, motor drivers) and the timing and scales the env and the
firmware agree on. Data only: the C headers are rendered from these by :mod:`sonarfollow.codegen`."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['PWM_MAX', 'NO_ECHO', 'Chip', 'UNO', 'Pin', 'DRIVES', 'PWM_OUTPUTS', 'BOOTLOADER_NOTE', 'Board', 'BOARDS', 'DEFAULT_BOARD', 'board', 'AVR_REGISTERS', 'Timing', 'max_ticks_for']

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
