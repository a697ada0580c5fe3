"""The robot's serial line on the host: ``sonarfollow monitor`` (a live view of the telemetry,
logged to CSV as it comes) and ``sonarfollow replay`` (the logged readings through the Python
int8 reference of the model the boot line names: the proof that the robot ran the exported
policy, bit for bit; plus plots of the log).

The line format is the firmware's (``sf_app.c``: ``telemetry()`` and the boot line; README
"Telemetry"): ``B sonarfollow ctrl=policy model=<crc32> selftest=ok reset=... board=...`` at
boot, then one ``T`` line per control period, parsed by :class:`Telemetry`; a bring-up build
prints ``W`` lines instead.

The log (CSV, one row per line received, flushed per row): ``host_s`` (seconds since the
monitor started), ``kind`` (``B``, ``T``, ``W``, or ``?`` for a line that is none of them), the
ten telemetry fields (empty unless ``T``), and ``text`` (the line as received, for ``B``/``W``/``?``).
"""

from __future__ import annotations

import csv
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sonarfollow.agents.firmware_agent import FirmwareError, Telemetry
from sonarfollow.common.paths import GENERATED_DIR
from sonarfollow.contract import InputState, NO_ECHO, ObservationSpec, PWM_MAX
from sonarfollow.export.cgen import load_header_model, model_crc32

FIELDS = ["seq", "ticks_l", "ticks_r", "status_l", "status_r", "pwm_l", "pwm_r", "mode", "infer_cycles",
          "step_cycles"]
COLUMNS = ["host_s", "kind", *FIELDS, "text"]
MODES = {0: "run", 1: "wait-first", 2: "sonar-fault", 3: "lost", 4: "selftest-FAIL"}
STATUS = {0: "ok", 1: "no-echo", 2: "SILENT"}
US_PER_CM = 58.0
"""The README's conversion of echo ticks to cm (cm = ticks * 4 / 58) for the live view."""
SHIPPED_EXPORT = GENERATED_DIR


class TelemetryError(ValueError):
    """A log or a boot line that cannot be read as what it claims to be (a header that cannot:
    :class:`sonarfollow.export.cgen.HeaderError`)."""


def parse_boot(line: str) -> dict[str, str]:
    """``key=value`` fields of a boot line (``B sonarfollow ctrl=policy model=... ...``)."""
    if not line.startswith("B sonarfollow"):
        raise TelemetryError(f"not a boot line: {line!r}")
    return dict(m.groups() for m in re.finditer(r"(\w+)=(\S+)", line))


# -- monitor -------------------------------------------------------------------------------------
@dataclass
class LiveView:
    """A terminal view of the latest period (redrawn in place on a terminal; on a pipe, one
    line every ``every`` periods)."""

    out: object = sys.stdout
    every: int = 17
    lines: int = 0
    last: Telemetry | None = None
    started: float = field(default_factory=time.monotonic)

    @property
    def tty(self) -> bool:
        return hasattr(self.out, "isatty") and self.out.isatty()

    def message(self, text: str) -> None:
        self.out.write(("\r\033[K" if self.tty else "") + text + "\n")
        self.out.flush()

    def show(self, t: Telemetry) -> None:
        self.lines += 1
        self.last = t
        if not self.tty and (self.lines - 1) % self.every:
            return
        side = []
        for s, name in enumerate("LR"):
            r = (f"{t.ticks[s] * 4 / US_PER_CM / 100:5.2f} m" if t.status[s] == 0 else
                 f"{STATUS.get(t.status[s], t.status[s]):>7}")
            side.append(f"{name} {r}")
        rate = self.lines / max(time.monotonic() - self.started, 1e-9)
        text = (f"seq {t.seq:5d} | {' '.join(side)} | pwm {t.pwm[0]:+4d} {t.pwm[1]:+4d} | "
                f"{MODES.get(t.mode, t.mode):>13} | infer {t.infer_cycles:5d} step {t.step_cycles:5d} cyc | "
                f"{rate:4.1f} lines/s")
        if self.tty:
            self.out.write("\r\033[K" + text)
            self.out.flush()
        else:
            self.message(text)


class CsvLog:
    """The monitor's log: a row per line, flushed as it is written (nothing lost on Ctrl-C)."""

    def __init__(self, path: Path):
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(path, "w", newline="", buffering=1)
        self.w = csv.writer(self.f)
        self.w.writerow(COLUMNS)
        self.t0 = time.monotonic()

    def row(self, kind: str, t: Telemetry | None = None, text: str = "") -> None:
        vals = ([t.seq, *t.ticks, *t.status, *t.pwm, t.mode, t.infer_cycles, t.step_cycles] if t else [""] * 10)
        self.w.writerow([f"{time.monotonic() - self.t0:.3f}", kind, *vals, text])
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def handle_line(line: str, log: CsvLog, view: LiveView) -> str:
    """Log and show one received line; its kind."""
    line = line.strip()
    if not line:
        return ""
    if line.startswith("T "):
        try:
            t = Telemetry.parse(line)
        except (FirmwareError, ValueError):
            log.row("?", text=line)  # a line cut by a reset or a noisy wire: kept, not believed
            return "?"
        log.row("T", t)
        view.show(t)
        return "T"
    kind = "B" if line.startswith("B ") else "W" if line.startswith("W ") else "?"
    log.row(kind, text=line)
    if kind in "BW":
        view.message(line)
    return kind


def monitor(port: str, log_path: str | Path | None = None, baud: int = 250_000, max_lines: int | None = None,
            out=sys.stdout) -> dict:
    """Read the robot's serial line until Ctrl-C, the port closing, or ``max_lines`` telemetry
    lines; log every line to CSV as it comes. Returns a summary (lines per kind, the log)."""
    import serial

    path = Path(log_path) if log_path else Path(f"telemetry-{time.strftime('%Y%m%d-%H%M%S')}.csv")
    try:
        ser = serial.Serial(port, baud, timeout=0.5)
    except (serial.SerialException, ValueError) as exc:
        raise TelemetryError(f"cannot open serial port {port!r} at {baud} baud: {exc}") from None
    log, view = CsvLog(path), LiveView(out)
    counts = {"B": 0, "T": 0, "W": 0, "?": 0}
    ended = "stopped"
    view.message(f"monitor: {port} at {baud} baud, logging to {path} (Ctrl-C to stop)")
    buf = b""
    try:
        while max_lines is None or counts["T"] < max_lines:
            try:
                chunk = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:  # unplugged, or the pty's other side closed
                ended = f"port closed ({exc})"
                break
            buf += chunk
            while b"\n" in buf and (max_lines is None or counts["T"] < max_lines):
                raw, buf = buf.split(b"\n", 1)
                kind = handle_line(raw.decode("ascii", "replace"), log, view)
                if kind:
                    counts[kind] += 1
    except KeyboardInterrupt:
        ended = "interrupted (Ctrl-C)"
    finally:
        ser.close()
        log.close()
    view.message(f"monitor: {ended}; {counts['T']} telemetry lines, {counts['B']} boot lines, "
                 f"{counts['?']} unreadable; log {path}")
    return {"log": path, "counts": counts, "ended": ended}


# -- the model to replay against ------------------------------------------------------------
def load_model(export: str | Path | None = None, model: str | Path | None = None, env_config: str | None = None):
    """The QuantModel to replay against: an exported header (a file or its folder; the shipped
    one by default), or a trained model quantised now (``sonarfollow export``'s path)."""
    if model is not None:
        from sonarfollow.export.export import build_c_export

        return build_c_export(model, env_config)[0]
    return load_header_model(export if export is not None else SHIPPED_EXPORT)


# -- replay ----------------------------------------------------------------------------------------
@dataclass
class Segment:
    """The periods between two boots (the firmware's memory starts over at each)."""

    boot: dict[str, str]
    rows: list[Telemetry]
    host_s: list[float]


def read_log(path: str | Path) -> list[Segment]:
    path = Path(path)
    if not path.is_file():
        raise TelemetryError(f"no telemetry log at {path}")
    segs: list[Segment] = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames != COLUMNS:
            raise TelemetryError(f"{path}: not a monitor log (columns {reader.fieldnames}, expected {COLUMNS})")
        for n, row in enumerate(reader, start=2):
            if row["kind"] == "B":
                segs.append(Segment(parse_boot(row["text"]), [], []))
            elif row["kind"] == "T":
                try:
                    v = [int(row[k]) for k in FIELDS]
                except ValueError:
                    raise TelemetryError(f"{path}:{n}: a T row with a non-integer field: {row}") from None
                if not segs:
                    segs.append(Segment({}, [], []))  # the monitor started after the boot
                segs[-1].rows.append(Telemetry(v[0], (v[1], v[2]), (v[3], v[4]), (v[5], v[6]), v[7], v[8], v[9]))
                segs[-1].host_s.append(float(row["host_s"]))
    return segs


@dataclass
class ReplayResult:
    checked: int = 0
    equal: int = 0
    unverifiable: int = 0
    """Driving periods whose inputs the log cannot rebuild (after a gap in the sequence)."""
    not_driving: int = 0
    mismatches: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    """Boot lines naming another model, failed self-tests, gaps: why a log proves less."""

    @property
    def ok(self) -> bool:
        return self.checked > 0 and self.equal == self.checked and not self.mismatches and not any(
            p.startswith("model") or p.startswith("self-test") for p in self.problems)


def _resync_periods(spec: ObservationSpec) -> int:
    """Periods after a gap before every input is known again from the log alone."""
    memory = any(f.kind in ("SINCE_ECHO", "LAST_RANGE") for f in spec.features)
    return spec.memory_periods + spec.history if memory else spec.history


def replay(segments: list[Segment], q) -> ReplayResult:
    """Every driving period's command against the int8 reference fed the logged readings
    (``contract.InputState`` and ``export.quantize.forward_int``, as the in-the-loop tests do)."""
    from sonarfollow.export.quantize import forward_int

    res = ReplayResult()
    want = f"{model_crc32(q):08x}"
    for k, seg in enumerate(segments):
        where = f"boot {k}" if seg.boot else "before the first boot line"
        if seg.boot:
            if seg.boot.get("ctrl") != "policy":
                res.problems.append(f"model: {where} runs ctrl={seg.boot.get('ctrl')}, not an exported policy")
                continue
            if seg.boot.get("model") != want:
                res.problems.append(f"model: {where} says model={seg.boot.get('model')}, the export is {want}")
                continue
            if seg.boot.get("selftest") != "ok":
                res.problems.append(f"self-test: {where} says selftest={seg.boot.get('selftest')}")
        else:
            res.problems.append(f"{where}: {len(seg.rows)} periods with no model named; checked after resync")
        state, prev = InputState(q.inputs), (0, 0)
        blind = 0 if seg.boot else _resync_periods(q.inputs)
        last = None
        for t in seg.rows:
            if last is not None and t.seq != (last + 1) & 0xFFFF:
                res.problems.append(f"gap: {where} jumps from seq {last} to {t.seq} (lines lost)")
                state, blind = InputState(q.inputs), _resync_periods(q.inputs)
            last = t.seq
            state.push(tuple(tk if st == 0 else NO_ECHO for tk, st in zip(t.ticks, t.status)))
            if t.mode != 0:
                res.not_driving += 1
            elif blind > 0:
                res.unverifiable += 1
            else:
                ref = tuple(int(v) for v in forward_int(q, state.firmware_inputs(prev))[0])
                res.checked += 1
                if ref == t.pwm:
                    res.equal += 1
                elif len(res.mismatches) < 20:
                    res.mismatches.append(f"{where}, seq {t.seq}: robot {t.pwm}, exported policy {ref}")
            blind = max(blind - 1, 0)
            prev = t.pwm
    return res


def plot_log(segments: list[Segment], out: str | Path) -> Path:
    """Ranges, commands and modes over time (host seconds), one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for k, seg in enumerate(segments):
        if not seg.rows:
            continue
        ts = np.array(seg.host_s)
        for s, (name, c) in enumerate((("left", "tab:blue"), ("right", "tab:orange"))):
            m = np.array([t.ticks[s] * 4 / US_PER_CM / 100 if t.status[s] == 0 else np.nan for t in seg.rows])
            ax[0].plot(ts, m, color=c, label=f"{name}" if k == 0 else None, lw=1)
            ax[1].plot(ts, [t.pwm[s] for t in seg.rows], color=c, label=f"{name}" if k == 0 else None, lw=1)
        ax[2].step(ts, [t.mode for t in seg.rows], where="post", color="k", lw=1)
        if seg.boot:
            for a in ax:
                a.axvline(ts[0], color="r", ls=":", lw=1)
    ax[0].set_ylabel("range [m]\n(gaps: no echo)")
    ax[1].set_ylabel(f"command [PWM of {PWM_MAX}]")
    ax[2].set_ylabel("mode")
    ax[2].set_yticks(list(MODES), list(MODES.values()))
    ax[2].set_xlabel("host time [s] (dotted: a boot)")
    ax[0].legend(loc="upper right")
    ax[1].legend(loc="upper right")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def replay_main(log: str, export: str | None = None, model: str | None = None, env_config: str | None = None,
                plot: str | None = None) -> int:
    """``sonarfollow replay LOG``: print the verdict; 0 when every checked command is equal."""
    segments = read_log(log)
    q = load_model(export, model, env_config)
    res = replay(segments, q)
    print(f"replay {log} against the export with CRC-32 {model_crc32(q):08x}: {len(segments)} boot(s), "
          f"{sum(len(s.rows) for s in segments)} periods")
    for p in res.problems:
        print(f"  note: {p}")
    for m in res.mismatches:
        print(f"  MISMATCH {m}")
    print(f"  {res.equal} of {res.checked} driving commands equal the exported policy's "
          f"({res.not_driving} periods not driving, {res.unverifiable} unverifiable after a gap)")
    path = plot_log(segments, plot or Path(log).with_suffix(".png"))
    print(f"  plots: {path}")
    print("  verdict: " + ("EQUAL -- the robot ran the exported policy" if res.ok else "NOT PROVEN"))
    return 0 if res.ok else 1
