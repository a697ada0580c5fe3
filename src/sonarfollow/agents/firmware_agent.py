"""The real firmware binary as the controller: the ELF runs on a simulated ATmega328P (simavr,
``firmware/sim/harness``) and sees the world's sonar echoes at the pin level.

Per control period the agent hands the harness the period's two echo pulse widths (from
``info["echo_us"]``) and reads back the motor command the firmware applies at the start of the
next period (the board's PWM compare registers and direction or forward/reverse/enable pins),
plus the firmware's telemetry lines — which carry what it measured, so its commands can be
checked against the Python int8 reference exactly.

The harness is built per board (``firmware/sim/harness-<board>``, from the generated board
header); the board of an ELF is read from the ELF itself (its boot line's ``board=`` string).
"""

from __future__ import annotations

import fcntl
import hashlib
import math
import re
import statistics
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sonarfollow.common.paths import FIRMWARE_BUILD_DIR, FIRMWARE_DIR
from sonarfollow.contract import BOARDS, DEFAULT_BOARD, PWM_MAX, Timing, board as board_named

DEFAULT_ELF = FIRMWARE_BUILD_DIR / "build-policy" / "sonarfollow.elf"


def harness_path(board: str = DEFAULT_BOARD) -> Path:
    """The simavr harness built for ``board`` (its pins, driver and timers)."""
    board_named(board)
    return FIRMWARE_BUILD_DIR / "sim" / f"harness-{board}"


HARNESS = harness_path(DEFAULT_BOARD)


class FirmwareError(RuntimeError):
    """The harness or the firmware did not behave: not built, crashed, or out of protocol."""


@dataclass
class Telemetry:
    """One ``T`` line: see the README's Telemetry section."""

    seq: int
    ticks: tuple[int, int]
    status: tuple[int, int]
    pwm: tuple[int, int]
    mode: int
    infer_cycles: int
    step_cycles: int

    @classmethod
    def parse(cls, line: str) -> "Telemetry":
        f = [int(x) for x in line.split()[1:]]
        if len(f) != 10:
            raise FirmwareError(f"telemetry line has {len(f)} fields, expected 10: {line!r}")
        return cls(f[0], (f[1], f[2]), (f[3], f[4]), (f[5], f[6]), f[7], f[8], f[9])


@contextmanager
def _build_lock():
    """One build of this checkout's firmware at a time, across processes (parallel evaluation
    workers all make sure of the harness and the ELF when they start)."""
    key = hashlib.sha1(str(FIRMWARE_DIR).encode()).hexdigest()[:12]
    with open(Path(tempfile.gettempdir()) / f"sonarfollow-firmware-{key}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _make(*args: str) -> None:
    # the build reads the contract with this Python (the one that has the package and numpy)
    res = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"PYTHON={sys.executable}", *args],
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise FirmwareError(f"make -C firmware {' '.join(args)} failed:\n{res.stdout[-2000:]}{res.stderr[-2000:]}")


def _harness_sources(board: str) -> list[Path]:
    gen = FIRMWARE_DIR / "sonarfollow" / "src" / "generated"
    return [FIRMWARE_DIR / "sim" / "harness.c", gen / "sf_contract.h", gen / f"sf_board_{board}.h"]


def ensure_harness(board: str = DEFAULT_BOARD) -> Path:
    """Build the board's simavr harness if it is missing or older than its sources (make, no
    downloads)."""
    path = harness_path(board)

    def stale() -> bool:
        return not path.exists() or any(p.stat().st_mtime > path.stat().st_mtime for p in _harness_sources(board))

    if stale():
        with _build_lock():
            if stale():
                _make("sim", f"BOARD={board}", f"SIM_DIR={path.parent}")
    return path


def _firmware_sources() -> list[Path]:
    src = FIRMWARE_DIR / "sonarfollow"
    return [p for p in src.rglob("*") if p.is_file()] + [FIRMWARE_DIR / "Makefile", FIRMWARE_DIR / "arduino.mk"]


def ensure_firmware(elf: Path = DEFAULT_ELF) -> Path:
    """The firmware ELF; the default policy build is made when missing or older than its sources
    (an installed package upgraded in place keeps its cache folder: its old build is not reused)."""
    def stale() -> bool:
        return not elf.exists() or any(p.stat().st_mtime > elf.stat().st_mtime for p in _firmware_sources())

    if elf != DEFAULT_ELF:
        if not elf.exists():
            raise FirmwareError(f"firmware ELF not found: {elf} (build it with make -C firmware)")
        return elf
    if stale():
        with _build_lock():
            if stale():
                _make(f"BUILD={elf.parent}")
    return elf


_ELF_BOARD = re.compile(rb"B sonarfollow board=([a-z0-9_]+)[ \x00]")


def board_of_elf(elf: str | Path) -> str:
    """The board a firmware ELF was built for: the ``board=`` string of its boot line, in flash.
    An ELF without one was built before there were board profiles: an Uno build."""
    found = {m.group(1).decode() for m in _ELF_BOARD.finditer(Path(elf).read_bytes())}
    if not found:
        return "uno"
    if len(found) != 1 or not found <= set(BOARDS):
        raise FirmwareError(f"{elf}: cannot tell its board (boot-line board= strings {sorted(found)}; "
                            f"boards {sorted(BOARDS)}); rebuild it with make -C firmware BOARD=<name>")
    return found.pop()


_SUMMARY = re.compile(r"harness: stopped \(state (\d+)\) at cycle (\d+); resets (\d+); "
                      r"steps (\d+), asleep (\d+) for (\d+) cycles")
_SRAM = re.compile(r"harness: sram never written (\d+) B of (\d+) at 0x[0-9a-f]+\.\.0x[0-9a-f]+; "
                   r"static data below (\d+) B, stack above (\d+) B")


def _last(pattern: re.Pattern, text: str, keys: tuple[str, ...]) -> dict[str, int]:
    m = None
    for m in pattern.finditer(text):
        pass
    return {} if m is None else dict(zip(keys, (int(v) for v in m.groups())))


def parse_summary(stderr: str) -> dict[str, int]:
    """The harness's last stderr lines: where the simulation stopped and how it slept (the step
    counts are since the last reset), and the SRAM the run never wrote (``sram_free``, of
    ``sram_b``), with what lies below it (``static_b``: .data, .bss, .noinit) and above it
    (``stack_b``: the deepest the stack reached since power-on, interrupts included). Empty
    when there is none (a harness killed mid-run). ``stack_overflow`` (1) when the never-written
    gap does not start where the ELF's static data ends: the stack reached it."""
    out = _last(_SUMMARY, stderr, ("state", "cycle", "resets", "steps", "sleep_steps", "sleep_cycles"))
    if out:
        out.update(_last(_SRAM, stderr, ("sram_free", "sram_b", "static_b", "stack_b")))
        if "harness: STACK OVERFLOW" in stderr:
            out["stack_overflow"] = 1
    return out


class FirmwareAgent:
    name = "firmware"

    def __init__(self, env_cfg=None, elf: str | Path | None = None, silent_after_s: float | None = None,
                 max_seconds: float = 3600.0, uart_fd: int | None = None):
        self.elf = ensure_firmware(Path(elf) if elf else DEFAULT_ELF)
        self.board = board_of_elf(self.elf)
        self.harness = ensure_harness(self.board)
        self.uart_fd = uart_fd
        """A file descriptor the harness copies the firmware's UART bytes to (a pty's master:
        the serial line a monitor reads), or None."""
        self.silent_after_s = silent_after_s
        if env_cfg is None:
            from sonarfollow.envs.config import load_env_config

            env_cfg = load_env_config()
        self.period_s = Timing.from_env(env_cfg).control_period_s
        self.max_seconds = max_seconds
        self.proc: subprocess.Popen | None = None
        self.telemetry: list[Telemetry] = []
        self.boots: list[str] = []
        """Every boot line; more than one means the MCU was reset (the watchdog)."""
        self.motor_cycles: list[int] = []
        self.motors: list[tuple[int, int]] = []
        """The motor command read at every left trigger (the start of a period)."""
        self._echo = (math.inf, math.inf)
        self.run_summary: dict[str, int] = {}
        """The last harness run's summary (``parse_summary``), set when it is closed."""

    # -- process ------------------------------------------------------------------------------
    def _start(self) -> None:
        self.close()
        cmd = [str(self.harness), str(self.elf), str(self.max_seconds)]
        if self.uart_fd is not None:
            cmd.append(str(self.uart_fd))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1,
                                     pass_fds=(self.uart_fd,) if self.uart_fd is not None else ())
        self.telemetry, self.motor_cycles, self.motors, self.boots, self._steps = [], [], [], [], 0
        self.boot_at: list[int] = []  # index into self.motors of the first trigger after each boot
        self._until_motor()  # boot, then the first trigger: motors off

    def _until_motor(self) -> tuple[int, int]:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith("M "):
                _, cyc, l, r = line.split()
                self.motor_cycles.append(int(cyc))
                self.motors.append((int(l), int(r)))
                return int(l), int(r)
            if line.startswith("T "):
                self.telemetry.append(Telemetry.parse(line))
            elif line.startswith("B "):
                self.boots.append(line.strip())
                self.boot_at.append(len(self.motors))
        err = self.proc.stderr.read() if self.proc.stderr else ""
        raise FirmwareError(f"the firmware harness ended unexpectedly: {err.strip()}")

    def close(self) -> None:
        if getattr(self, "proc", None) is not None:  # __init__ may have failed before setting it
            try:
                self.proc.stdin.close()
            except (OSError, ValueError):
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            try:
                self.run_summary = parse_summary(self.proc.stderr.read()) if self.proc.stderr else {}
            except (OSError, ValueError):
                self.run_summary = {}
            for stream in (self.proc.stdout, self.proc.stderr):
                if stream:
                    stream.close()
            self.proc = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: modules may be half torn down; the OS reaps it
            pass

    # -- agent interface ------------------------------------------------------------------------
    def reset(self) -> None:
        self._start()

    @property
    def boot(self) -> str:
        return self.boots[-1] if self.boots else ""

    def end_episode(self) -> dict:
        """The episode is over (``run_episode`` calls this last): close the harness, and return
        the median cycles per inference and per control step over the periods it drove and the
        deepest the stack went (``stack_b``, from the closed harness's summary). The next
        :meth:`reset` starts a new harness."""
        self.close()
        if self.run_summary.get("stack_overflow"):
            raise FirmwareError(f"{self.elf}: stack overflow: the stack reached the static data (.data/.bss) on the "
                                f"simulated chip (static {self.run_summary['static_b']} B, stack "
                                f"{self.run_summary['stack_b']} B below the top of the {self.run_summary['sram_b']} B): "
                                "its variables were overwritten; shrink what the firmware keeps on the stack")
        run = [t for t in self.telemetry if t.mode == 0]
        out = {"stack_b": self.run_summary["stack_b"]} if "stack_b" in self.run_summary else {}
        if run:
            out.update(infer_cycles=int(np.median([t.infer_cycles for t in run])),
                       step_cycles=int(np.median([t.step_cycles for t in run])))
        return out

    def observe(self, info: dict) -> None:
        self._echo = tuple(info["echo_us"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.proc is None:
            self._start()
        silent = self.silent_after_s is not None and self._steps * self.period_s >= self.silent_after_s
        w = [-1.0 if silent else (0.0 if not math.isfinite(x) else x) for x in self._echo]
        self.proc.stdin.write(f"E {w[0]:.3f} {w[1]:.3f}\n")
        self.proc.stdin.flush()
        self._steps += 1
        left, right = self._until_motor()
        return np.array([left / PWM_MAX, right / PWM_MAX], dtype=np.float32)


PEAK_STATS = ("stack_b",)
"""Episode statistics a suite summarises by their maximum (the others by their median)."""


def summarise_stats(per_episode: list[dict]) -> dict[str, int]:
    """A suite's firmware statistics from its episodes' :meth:`FirmwareAgent.end_episode`:
    the median of the cycle counts, the maximum of the stack depth, and over how many episodes
    the stack was measured (``stack_episodes``: a harness killed before its summary gives
    none)."""
    keys = sorted({k for x in per_episode for k in x})
    pick = lambda k, v: max(v) if k in PEAK_STATS else statistics.median(v)  # noqa: E731
    out = {k: int(pick(k, [x[k] for x in per_episode if k in x])) for k in keys}
    out["stack_episodes"] = sum("stack_b" in x for x in per_episode)
    return out
