"""The int8 kernel on the simulated ATmega328P (simavr): bit-exactness against the NumPy
reference and exact cycle counts, interrupts off.

``python -m sonarfollow.export.avrbench`` prints cycles per inference and per multiply-
accumulate for random actors of the sizes the firmware may take (16×16, 24×24, 32×32 with 8, 12
— the default observation — and 16 inputs); ``--profile`` times every layer on its own over
several shapes and fits cycles = fixed + per row · rows + per MAC · MACs per kind of layer (where
the cycles go). :func:`run_on_avr` is what the tests use.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sonarfollow.export.cgen import render_header
from sonarfollow.export.ckernel import FIRMWARE, SRC
from sonarfollow.export.quantize import QuantModel

BENCH = FIRMWARE / "bench"
AVR_CFLAGS = ["-mmcu=atmega328p", "-Os", "-std=gnu11", "-Wall", "-Wextra", "-Werror", "-DF_CPU=16000000UL"]
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass
class AvrRun:
    selftest: int
    """sf_policy_selftest()'s return code on the device (0 = ok)."""
    outputs: np.ndarray
    """(N, n_out) int16 outputs."""
    cycles: np.ndarray
    """(N,) cycles per inference, interrupts off, net of the timer read."""


def macs(q: QuantModel) -> int:
    return int(sum(l.w.size for l in q.layers))


def _inputs_header(x: np.ndarray, n_out: int) -> str:
    n, n_in = x.shape
    body = ",\n".join("    " + ", ".join(str(int(v)) for v in row) for row in x)
    return (f"#define SF_BENCH_N {n}\n#define SF_BENCH_N_IN {n_in}\n#define SF_BENCH_N_OUT {n_out}\n"
            f"static const int16_t sf_bench_in[{n * n_in}] SF_PROGMEM = {{\n{body}\n}};\n")


def build_bench(q: QuantModel, x: np.ndarray, out: Path, header: str | None = None) -> Path:
    """The bench ELF for ``q`` (or a given header text) over inputs ``x`` (N, n_in)."""
    if shutil.which("avr-gcc") is None:
        raise RuntimeError("avr-gcc is not installed (the AVR toolchain: make installs it)")
    x = np.atleast_2d(np.asarray(x, dtype=np.int64))
    if x.shape[1] != q.sizes[0]:
        raise ValueError(f"bench inputs have {x.shape[1]} features; the model takes {q.sizes[0]}")
    if np.abs(x).max(initial=0) > 32767:
        raise ValueError("bench inputs must fit int16")
    out.mkdir(parents=True, exist_ok=True)
    (out / "sf_policy_data.h").write_text(header or render_header(q, "sonarfollow avrbench", q.source_digest, "<bench>"))
    (out / "sf_bench_inputs.h").write_text('#include "sf_pgm.h"\n' + _inputs_header(x, q.sizes[-1]))
    elf = out / "bench.elf"
    srcs = [BENCH / "kernel.c", SRC / "sf_mlp.c", SRC / "sf_policy.c"] + sorted(SRC.glob("sf_mlp*.S"))
    cmd = ["avr-gcc", *AVR_CFLAGS, f"-I{out}", f"-I{SRC}", *map(str, srcs), "-o", str(elf)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"building the AVR bench failed:\n{' '.join(cmd)}\n{res.stderr}")
    return elf


def symbol_file_bytes(elf: Path) -> dict[str, tuple[int, int]]:
    """Where each data symbol's bytes lie in the ELF file: name -> (file offset, size), for
    symbols in .text (PROGMEM) and .data (its initial values, copied to SRAM at reset)."""
    sections = {}
    for line in subprocess.run(["avr-objdump", "-h", str(elf)], capture_output=True, text=True, check=True).stdout.splitlines():
        f = line.split()
        if len(f) >= 6 and f[1] in (".text", ".data"):
            sections[f[1]] = (int(f[3], 16), int(f[5], 16), int(f[2], 16))  # vma, file offset, size
    out = {}
    nm = subprocess.run(["avr-nm", "-S", "--defined-only", str(elf)], capture_output=True, text=True, check=True)
    for line in nm.stdout.splitlines():
        f = line.split()
        if len(f) != 4:
            continue
        addr, size, kind, name = int(f[0], 16), int(f[1], 16), f[2].lower(), f[3]
        sec = ".data" if kind == "d" else ".text" if kind == "t" else None
        if sec in sections:
            vma, off, _ = sections[sec]
            out[name] = (off + addr - vma, size)
    return out


def run_elf(elf: Path, n: int, n_out: int = 2, timeout: float = 120.0) -> AvrRun:
    """Run a bench ELF in simavr and parse its UART lines."""
    if shutil.which("simavr") is None:
        raise RuntimeError("simavr is not installed")
    res = subprocess.run(["simavr", "-m", "atmega328p", "-f", "16000000", str(elf)],
                         capture_output=True, text=True, timeout=timeout)
    text = _ANSI.sub("", res.stdout + res.stderr)
    selftest, rows = None, []
    for line in text.splitlines():
        line = line.rstrip(".").strip()
        if line.startswith("S "):
            selftest = int(line.split()[1])
        elif line.startswith("O "):
            rows.append([int(v) for v in line.split()[1:]])
    if selftest is None or len(rows) != n or not any(l.rstrip(".").strip() == "D" for l in text.splitlines()):
        raise RuntimeError(f"the AVR bench did not complete ({len(rows)} of {n} results):\n{text[-2000:]}")
    a = np.asarray(rows, dtype=np.int64).reshape(n, 1 + n_out)
    if np.any(a[:, 0] < 0):
        raise RuntimeError("sf_policy_run refused an input size on the AVR")
    return AvrRun(selftest, a[:, 1:], a[:, 0])


def run_on_avr(q: QuantModel, x: np.ndarray, workdir: Path | None = None) -> AvrRun:
    with tempfile.TemporaryDirectory(prefix="sfavrbench-") as d:
        out = Path(workdir or d)
        return run_elf(build_bench(q, x, out), len(np.atleast_2d(x)), q.sizes[-1])


def bench_spec(n_in: int):
    """The observation of a bench actor with ``n_in`` inputs: the default env config's when it
    has that many (12: ranges, previous duties, echo memory), else reading pairs and the previous
    action (8: 3 pairs + 2, 16: 7 pairs + 2)."""
    from sonarfollow.contract import ObservationSpec
    from sonarfollow.envs.config import load_env_config

    default = ObservationSpec.from_env(load_env_config())
    if n_in == default.n:
        return default
    if n_in % 2 or n_in < 4:
        raise ValueError(f"the bench's inputs are reading pairs and the previous action: n_in must be even "
                         f"and >= 4 (or {default.n}, the default observation), got {n_in}")
    return ObservationSpec.from_env(load_env_config(overrides={"observation": {
        "history": (n_in - 2) // 2, "features": ["ranges", "prev_duty"]}}))


def random_model(n_in: int, hidden: tuple[int, ...], seed: int = 0) -> QuantModel:
    """A quantised random actor with the observation of :func:`bench_spec`, calibrated on
    random observations."""
    from sonarfollow.export.actor import ActorMLP
    from sonarfollow.export.quantize import quantize

    rng = np.random.default_rng(seed)
    sizes = (n_in, *hidden, 2)
    ws = [(rng.standard_normal((b, a)) / np.sqrt(a)).astype(np.float32) for a, b in zip(sizes, sizes[1:])]
    bs = [(rng.standard_normal(b) * 0.1).astype(np.float32) for b in sizes[1:]]
    spec = bench_spec(n_in)
    obs = spec.random_observations(512, seed)
    return quantize(ActorMLP(ws, bs), spec, obs)


def shift_sweep_model(n_in: int, out_shifts: tuple[int, int], hidden: int = 31, seed: int = 0,
                      narrow: bool = False) -> QuantModel:
    """A hand-made integer model whose rows take every requantisation shift the kernel's paths
    tell apart: with ``hidden`` units, 8 → hidden → hidden → 2 whose hidden rows have shifts 0, 1,
    …, 30 (again from 0 past 31 rows), output rows ``out_shifts``; with ``hidden`` 0, one int16 →
    PWM layer. Weights are scaled to each row's shift and biases spread over the saturation
    points, so outputs land below, inside and above each row's range; a few first-layer rows get
    a bias beyond 24 bits (the 32-bit accumulator's saturation) — or, ``narrow``, every
    first-layer row stays within 24 bits (the exporter then picks the 24-bit int16 kernel)."""
    from sonarfollow.export.quantize import MAX_SHIFT, QLayer, forward_int

    rng = np.random.default_rng(seed)
    spec = bench_spec(n_in)
    x_max = spec.int_max()
    sizes = [n_in] + ([hidden, hidden] if hidden else []) + [2]
    layers = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        last = i == len(sizes) - 2
        s = np.asarray(out_shifts if last else [k % (MAX_SHIFT + 1) for k in range(b)], dtype=np.int64)
        in_max = x_max if i == 0 else np.full(a, 255)
        # w·x spread over about 300 · 2^s (capped by int8), the bias centring it on the row's range
        x_typ = spec.random_ints(256, seed) if i == 0 else rng.integers(0, 256, (256, a))
        w_cap = np.clip(np.ldexp(600.0, s) / in_max.sum(), 0.6, 2**22 / in_max.sum() if narrow and i == 0 else 127)
        w = np.rint(rng.uniform(-1, 1, (b, a)) * w_cap[:, None]).astype(np.int64)
        lo, hi = (-255, 255) if last else (0, 255)
        centre = (x_typ @ w.T).mean(axis=0)
        bias = np.rint(rng.uniform(lo - 40, hi + 40, b) * np.ldexp(1.0, s) - centre).astype(np.int64)
        limit = 2**23 - 1 - np.abs(w) @ in_max if narrow or i > 0 else 2**30
        bias = np.clip(bias, -limit, limit)
        if i == 0 and not narrow:
            big = rng.choice(b, min(4, b), replace=False)
            bias[big] = rng.choice([-1, 1], len(big)) * 2**26
        layers.append(QLayer(w.astype(np.int8), bias.astype(np.int32), s.astype(np.uint8), lo, hi))
    q = QuantModel(layers, spec, [], f"shift sweep {out_shifts}")
    q.golden_in = spec.random_ints(8, seed)
    q.golden_out = forward_int(q, q.golden_in)
    return q


def random_inputs(q: QuantModel, n: int, seed: int = 1) -> np.ndarray:
    """Integer inputs over the firmware's whole range of every feature."""
    return q.inputs.random_ints(n, seed)


SIZES = [(n_in, (h, h)) for h in (16, 24, 32) for n_in in (8, 12, 16)]

PROFILE_SHAPES = [(n_in, (h1, h2)) for n_in in (8, 16) for h1, h2 in ((8, 16), (16, 8), (24, 32), (32, 24), (32, 32))]
"""Shapes the profile fits its per-part costs on (rows in groups of four; int16 layers of 8 and
16 inputs, uint8 layers of 8 to 32 inputs, output layers of 8 to 32)."""
LAYER_KINDS = ("int16 -> uint8", "uint8 -> uint8", "uint8 -> int16")


def profile_layers(q: QuantModel, x: np.ndarray) -> np.ndarray:
    """Median cycles of each of the three layers of ``q`` on the AVR (interrupts off) over ``x``;
    checks the outputs bit for bit against the reference."""
    from sonarfollow.export.quantize import forward_int

    if len(q.layers) != 3:
        raise ValueError(f"the profile times three-layer actors, got {len(q.layers)} layers")
    with tempfile.TemporaryDirectory(prefix="sfavrprof-") as d:
        out = Path(d)
        build_bench(q, x, out)  # writes the headers
        elf = out / "profile.elf"
        cmd = ["avr-gcc", *AVR_CFLAGS, f"-I{out}", f"-I{SRC}", str(BENCH / "profile.c"), str(SRC / "sf_mlp.c"),
               "-o", str(elf)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"building the AVR profile failed:\n{' '.join(cmd)}\n{res.stderr}")
        res = subprocess.run(["simavr", "-m", "atmega328p", "-f", "16000000", str(elf)],
                             capture_output=True, text=True, timeout=120)
    rows = [[int(v) for v in l.rstrip(".").split()[1:]] for l in _ANSI.sub("", res.stdout + res.stderr).splitlines()
            if l.startswith("P ")]
    if len(rows) != len(x):
        raise RuntimeError(f"the AVR profile did not complete ({len(rows)} of {len(x)} results)")
    a = np.asarray(rows, dtype=np.int64)
    if not np.array_equal(a[:, 3:], forward_int(q, x)):
        raise RuntimeError("the AVR profile's outputs differ from forward_int")
    return np.median(a[:, :3], axis=0)


def profile(n: int = 16) -> dict[str, dict[str, float]]:
    """Per kind of layer, the least-squares fit cycles ≈ fixed + per_row · rows + per_mac · MACs
    (+ per_input · inputs) over :data:`PROFILE_SHAPES`, and the largest residual."""
    pts: dict[str, list[tuple[int, int, float]]] = {k: [] for k in LAYER_KINDS}
    for n_in, hidden in PROFILE_SHAPES:
        q = random_model(n_in, hidden)
        cyc = profile_layers(q, random_inputs(q, n))
        for kind, l, c in zip(LAYER_KINDS, q.layers, cyc):
            pts[kind].append((l.w.shape[1], l.w.shape[0], float(c)))
    fits = {}
    for kind, p in pts.items():
        y = np.array([c for *_, c in p])
        if len({o for _, o, _ in p}) > 1:
            a = np.array([[1.0, o, i * o, i] for i, o, _ in p])
            coef, *_ = np.linalg.lstsq(a, y, rcond=None)
            fit = dict(zip(("fixed", "per_row", "per_mac", "per_input"), coef))
        else:  # the output layer: always the same rows, so per row is in fixed and per input in per MAC
            o = p[0][1]
            a = np.array([[1.0, i * o] for i, _, _ in p])
            coef, *_ = np.linalg.lstsq(a, y, rcond=None)
            fit = {"fixed": coef[0], "per_row": float("nan"), "per_mac": coef[1], "per_input": float("nan")}
        fits[kind] = {**fit, "max_residual": float(np.abs(a @ coef - y).max())}
    return fits


def main(argv: list[str] | None = None) -> int:
    from sonarfollow.export.quantize import forward_int

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=64, help="inputs per actor (default 64)")
    ap.add_argument("--profile", action="store_true", help="per-layer profile: cycles per MAC, per row, per layer")
    args = ap.parse_args(argv)
    if args.n < 1:
        raise SystemExit(f"-n {args.n}: at least one input per actor")
    if args.profile:
        print("| layer | fixed | per row | per MAC | per input | max residual |  (cycles; output layer: 2 rows,"
              " per row in fixed, per input in per MAC)")
        print("|---|---|---|---|---|---|")
        for kind, f in profile(min(args.n, 16)).items():
            print(f"| {kind} | {f['fixed']:.0f} | {f['per_row']:.1f} | {f['per_mac']:.2f} | {f['per_input']:.1f} "
                  f"| {f['max_residual']:.0f} |")
        return 0
    print("| actor | MACs | cycles (median, min–max) | cycles/MAC | bit-exact |")
    print("|---|---|---|---|---|")
    ok = True
    for n_in, hidden in SIZES:
        q = random_model(n_in, hidden)
        x = random_inputs(q, args.n)
        r = run_on_avr(q, x)
        exact = bool(np.array_equal(r.outputs, forward_int(q, x))) and r.selftest == 0
        ok &= exact
        m = macs(q)
        med = float(np.median(r.cycles))
        print(f"| {n_in}→{'→'.join(map(str, hidden))}→2 | {m} | {med:.0f} ({r.cycles.min()}–{r.cycles.max()}) "
              f"| {med / m:.2f} | {'yes' if exact else 'NO'} |")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
