"""The ``sonarfollow`` command line: one subcommand per job."""

from __future__ import annotations

import argparse
import sys


def _bench(args) -> int:
    from sonarfollow.envs.bench import main

    main(args.steps, args.repeats, args.seed)
    return 0


def _evaluate(args) -> int:
    from sonarfollow.agents.evaluate import evaluate

    evaluate(args.agent, args.env_config, args.seeds, args.workers, args.out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sonarfollow", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("bench", help="env steps/s against the bare pymunk floor")
    b.add_argument("--steps", type=int, default=5000)
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--seed", type=int, default=0)
    b.set_defaults(func=_bench)

    e = sub.add_parser("evaluate", help="run the fixed scenario suite and write metrics and plots")
    e.add_argument("--agent", default="s-path",
                   help="s-path | firmware | int8[:MODEL] | path to a trained policy (run folder or .zip)")
    e.add_argument("--seeds", type=int, default=5, help="held-out seeds per scenario")
    e.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    e.add_argument("--env-config", default=None, help="partial YAML over configs/env/default.yaml")
    e.add_argument("--out", default=None, help="results folder (default results/<agent>)")
    e.set_defaults(func=_evaluate)
    return p


def main(argv: list[str] | None = None) -> int:
    from sonarfollow.envs.config import ConfigError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"sonarfollow {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
