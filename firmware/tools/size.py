#!/usr/bin/env python3
"""Print the flash and static SRAM of a firmware ELF and fail over the Uno's hard limits.

flash = .text + .data (initialised data is stored in flash too); SRAM = .data + .bss (static;
the stack comes on top). Over a goal only warns; over a budget (the board's flash less 10 %
headroom, 3/4 of the SRAM: ``sonarfollow/contract/board.py``) or a hard limit exits 1, naming which.
"""
import argparse
import subprocess
import sys


def sections(elf: str) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", elf], capture_output=True, text=True, check=True).stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("elf")
    ap.add_argument("--flash-limit", type=int, required=True)
    ap.add_argument("--sram-limit", type=int, required=True)
    ap.add_argument("--flash-goal", type=int, required=True)
    ap.add_argument("--sram-goal", type=int, required=True)
    ap.add_argument("--flash-budget", type=int, default=None, help="refuse over this (default: the limit)")
    ap.add_argument("--sram-budget", type=int, default=None, help="refuse static SRAM over this (default: the limit)")
    a = ap.parse_args()
    s = sections(a.elf)
    flash = s.get(".text", 0) + s.get(".data", 0)
    sram = s.get(".data", 0) + s.get(".bss", 0) + s.get(".noinit", 0)
    print(f"{a.elf}: flash {flash} B of {a.flash_limit} ({100 * flash / a.flash_limit:.1f} %), "
          f"static SRAM {sram} B of {a.sram_limit} ({100 * sram / a.sram_limit:.1f} %)")
    ok = True
    for what, v, goal, budget, limit in (("flash", flash, a.flash_goal, a.flash_budget, a.flash_limit),
                                         ("SRAM", sram, a.sram_goal, a.sram_budget, a.sram_limit)):
        if v > limit:
            print(f"ERROR: {what} {v} B exceeds the ATmega328P's {limit} B", file=sys.stderr)
            ok = False
        elif budget is not None and v > budget:
            print(f"ERROR: {what} {v} B exceeds the build's budget of {budget} B (the board's {limit} B less its "
                  "headroom: sonarfollow/contract/board.py); shrink the model or the firmware", file=sys.stderr)
            ok = False
        elif v > goal:
            print(f"warning: {what} {v} B is over the project's goal of {goal} B", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
