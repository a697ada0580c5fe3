#!/usr/bin/env python3
"""Cycles per inference of the shipped policy in the firmware loop, and the interrupts' share.

Runs the firmware (built from the committed header) in simavr for one 30 s ``cruise`` episode
(seed 0) and reads its own cycle counter per inference — interrupts included. Then it rebuilds
each period's integer inputs from the telemetry (``InputState``, checked: they must reproduce
the logged PWM) and runs the same inputs on the bench build, which has no interrupts. The
difference per inference is what the ISRs (the Timer0 tick) cost.

    .venv/bin/python firmware/tools/loop_cycles.py [--out DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="build folder (default: a temporary one)")
    args = ap.parse_args(argv)

    from sonarfollow.evaluation.evaluate import run_episode
    from sonarfollow.agents.firmware_agent import FIRMWARE_DIR, FirmwareAgent
    from sonarfollow.contract import InputState
    from sonarfollow.envs.config import load_env_config
    from sonarfollow.envs.sonar_follow import SonarFollowEnv
    from sonarfollow.export.avrbench import build_bench, run_elf
    from sonarfollow.export.cgen import load_header_model
    from sonarfollow.export.quantize import forward_int

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        header = FIRMWARE_DIR / "sonarfollow" / "src" / "generated" / "sf_policy_data.h"
        build = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"PYTHON={sys.executable}", f"BUILD={out / 'fw'}"],
                               capture_output=True, text=True)
        if build.returncode != 0:
            print(f"firmware build failed:\n{build.stdout[-1500:]}{build.stderr[-1500:]}", file=sys.stderr)
            return 1
        q = load_header_model(header)
        env = SonarFollowEnv(load_env_config())
        agent = FirmwareAgent(env.cfg, elf=out / "fw" / "sonarfollow.elf")
        try:
            run_episode(agent, env, "cruise", 0)
        finally:
            agent.close()
        tel = agent.telemetry
        loop = np.array([t.infer_cycles for t in tel])
        following = np.array([t.infer_cycles for t in tel if t.mode == 0])  # as FirmwareAgent.end_episode counts
        state, xs, prev = InputState(q.inputs), [], (0, 0)
        for t in tel:  # the inputs the firmware computed, rebuilt as it does
            state.push(t.ticks)
            xs.append(state.firmware_inputs(prev)[0])
            prev = t.pwm
        x = np.array(xs)
        ok = (forward_int(q, x) == np.array([t.pwm for t in tel])).all(axis=1)
        print(f"in the loop (interrupts included): median {np.median(following):.0f} cycles per inference over the "
              f"{len(following)} periods following the leader ({np.median(loop):.0f} over all {len(loop)})")
        print(f"inputs rebuilt from the telemetry reproduce the logged PWM in {ok.sum()} of {len(ok)} periods")
        bench = run_elf(build_bench(q, x[ok], out / "bench", header=header.read_text()), int(ok.sum()))
        print(f"the same inputs on the bench (no interrupts): median {np.median(bench.cycles):.0f}, "
              f"mean {bench.cycles.mean():.0f}")
        d = loop[ok] - bench.cycles
        base = int(d.min())  # the counter's own overhead: what a period without a tick differs by
        hit = d > base
        print(f"ISR share: a tick in {hit.mean():.0%} of inferences, +{np.median(d[hit]) - base:.0f} cycles when it "
              f"lands; {d.mean() - base:.0f} cycles per inference on average "
              f"({(d.mean() - base) / bench.cycles.mean():.2%})" if hit.any() else "ISR share: no tick landed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
