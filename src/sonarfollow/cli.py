"""The ``sonarfollow`` command line: one subcommand per job."""

from __future__ import annotations

import argparse
import os
import sys
import traceback


def _bench(args) -> int:
    from sonarfollow.envs.bench import main

    main(args.steps, args.repeats, args.seed, processes=not args.one_process)
    if args.firmware or args.suite_workers:
        from sonarfollow.evaluation.firmware_bench import bench_main as firmware_bench

        firmware_bench(args.firmware, tuple(args.suite_workers), args.seed)
    return 0


def _evaluate(args) -> int:
    from sonarfollow.evaluation.evaluate import evaluate

    evaluate(args.agent, args.env_config, args.seeds, args.workers, args.out, robustness=args.robustness)
    return 0


def _train(args) -> int:
    from sonarfollow.training.train import train

    overrides = {"total_timesteps": args.steps} if args.steps is not None else None
    if args.seeds:
        from sonarfollow.training.train import train_seeds

        if args.resume:
            raise ValueError("--seeds trains fresh runs; resume them one by one with --resume RUN")
        seeds = _seed_list(args.seeds)
        train_seeds(args.config, seeds, args.runs_dir, overrides=overrides)
        return 0
    train(args.config, args.resume, args.runs_dir, overrides=overrides)
    return 0


def _export(args) -> int:
    from sonarfollow.export.export import main

    return main(args.model, args.out, args.format, args.env_config, args.qat)


def _run(args) -> int:
    from sonarfollow.pipeline.run import Pipeline

    Pipeline(args.config, quick=args.quick, out=args.out, from_shipped=args.from_shipped or None).run(args.stage)
    return 0


def _tune_s_path(args) -> int:
    from sonarfollow.evaluation.tune_s_path import main

    return main(args.seeds, args.write, args.env_config)


def _compare(args) -> int:
    from sonarfollow.evaluation.compare import main

    return main(args.groups, args.seeds, args.workers, args.out, args.env_config)


def _seed_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"--seeds takes comma-separated integers (e.g. 0,1,2), got {text!r}") from None


def _teacher(args) -> int:
    from sonarfollow.training.teacher import run

    run(args.init, _seed_list(args.seeds), args.steps, args.dagger_rounds, args.episodes, args.out,
        args.eval_seeds, args.config, args.workers)
    return 0


def _sensitivity(args) -> int:
    from sonarfollow.evaluation.sensitivity import main

    return main(args.agent, args.seeds, args.workers, args.out, args.env_config, args.ranges, args.leave_out,
                args.groups)


def _int8_check(args) -> int:
    from sonarfollow.evaluation.int8_check import main

    return main(args.model, args.perturbations, args.seeds, args.workers, args.out, args.env_config, args.qat)


def _fidelity(args) -> int:
    from sonarfollow.evaluation.fidelity import main

    return main(args.model, args.seeds, args.firmware, args.workers, args.out, args.env_config, args.qat)


def _ship(args) -> int:
    from sonarfollow.export.ship import ship

    model, moved = ship(args.run, allow_unfinished=args.allow_unfinished)
    print(f"shipped {model} (and firmware/sonarfollow/src/generated/sf_policy_data.h)")
    if moved:
        print(f"moved the previous policy's report to {moved}; `make run ARGS=--from-shipped` evaluates this one "
              "(into runs/run__default__shipped/)")
    return 0


def _sweep(args) -> int:
    from sonarfollow.training.sweep import run_sweep, write_best

    if args.best:
        write_best(args.config, args.best, args.storage, args.runs_dir)
    else:
        run_sweep(args.config, args.storage, args.runs_dir)
    return 0


def _monitor(args) -> int:
    from sonarfollow.telemetry.monitor import monitor

    monitor(args.port, args.log, args.baud, args.max_lines)
    return 0  # Ctrl-C is how a monitor ends: the log is complete, not an error


def _replay(args) -> int:
    from sonarfollow.telemetry.monitor import replay_main

    if args.export and args.model:
        raise ValueError("--export and --model name the policy two ways; give one")
    return replay_main(args.log, args.export, args.model, args.env_config, args.plot)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in the one-line form of every other error (exit 2 as before)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _count(text: str) -> int:
    """A positive whole number for --steps, --seeds, ..."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be at least 1")
    return n


TRUST_HELP = ("load a model file that needs unpickling (a foreign SB3 zip or VecNormalize pickle): runs code from "
              "the file; only for files you trust")
UNFINISHED_HELP = ("use a model of a run folder whose training did not finish (its meta.json status: running, "
                   "killed?, failed, interrupted)")


def _model_flags(parser: argparse.ArgumentParser, unfinished: bool = True) -> None:
    """The flags of a command that loads a model file (and, with ``unfinished``, may be given
    one in a run folder)."""
    parser.add_argument("--trust-model", action="store_true", help=TRUST_HELP)
    if unfinished:
        parser.add_argument("--allow-unfinished", action="store_true", help=UNFINISHED_HELP)


def _int8_vs_float_flags(parser: argparse.ArgumentParser) -> None:
    """The flags ``int8-check`` and ``fidelity`` share after their own."""
    parser.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    parser.add_argument("--env-config", default=None,
                        help="partial YAML over configs/env/default.yaml (randomisation off)")
    parser.add_argument("--qat", choices=("on", "off"), default=None, help="as for export")
    _model_flags(parser)


def model_paths(args: argparse.Namespace) -> list[str]:
    """The model paths (files or run folders) a parsed command line names (not ship's run:
    ``ship`` checks it itself, called from anywhere)."""
    from sonarfollow.agents.registry import model_in_spec

    cmd = args.command
    if cmd in ("evaluate", "sensitivity"):
        paths = [model_in_spec(args.agent)]
    elif cmd in ("export", "int8-check", "fidelity", "replay"):
        paths = [args.model]
    elif cmd == "teacher":
        paths = [args.init]
    elif cmd == "compare":  # NAME=RUN[,RUN...]; a malformed one is compare's to report
        paths = [model_in_spec(r) for g in args.groups if "=" in g for r in g.partition("=")[2].split(",") if r]
    else:
        paths = []
    return [p for p in paths if p]


def check_models(args: argparse.Namespace) -> None:
    """Before a command runs: ``--trust-model`` passed on to the loader (through the environment,
    so that worker processes see it too), and every model it names refused if its run folder's
    training did not finish (unless ``--allow-unfinished``)."""
    from sonarfollow.common.runstate import require_finished

    if getattr(args, "trust_model", False):  # the loader (export/actor.py) reads it here and in every worker
        from sonarfollow.export.actor import TRUST_MODEL_ENV

        os.environ[TRUST_MODEL_ENV] = "1"
    if hasattr(args, "allow_unfinished"):
        for path in model_paths(args):
            require_finished(path, args.allow_unfinished)


def _add_job_commands(sub) -> None:
    """The subcommands of the main job and its steps: run, train, evaluate, export, ship."""
    r = sub.add_parser("run", help="the whole job: baseline, train, evaluate, export, firmware in the loop, report")
    r.add_argument("--config", default=None, help="run YAML (default configs/run/default.yaml)")
    r.add_argument("--quick", action="store_true", help="tiny budgets: everything in a few minutes")
    r.add_argument("--from-shipped", action="store_true", help="skip training: start from the shipped policy")
    r.add_argument("--stage", default=None, help="run only this stage (baseline, train, evaluate, export, int8, firmware, loop)")
    r.add_argument("--out", default=None, help="run folder (default runs/run__<config>[__quick])")
    _model_flags(r, unfinished=False)  # the shipped policy (--from-shipped) or the models it trains
    r.set_defaults(func=_run)

    t = sub.add_parser("train", help="train PPO; writes a run folder under runs/")
    t.add_argument("--config", default=None, help="training YAML (default configs/train/ppo.yaml)")
    t.add_argument("--resume", default=None, metavar="RUN", help="continue a run folder from its checkpoint")
    t.add_argument("--steps", type=_count, default=None, help="override total_timesteps")
    t.add_argument("--seeds", default=None, help="train one run per seed (e.g. 0,1,2) and table them (mean, min, max)")
    t.add_argument("--runs-dir", default="runs")
    _model_flags(t, unfinished=False)  # --resume loads the run's checkpoint
    t.set_defaults(func=_train)

    e = sub.add_parser("evaluate", help="run the fixed scenario suite and write metrics and plots")
    e.add_argument("--agent", default="s-path",
                   help="s-path[:CONFIG] | oracle | firmware[:ELF] | int8[:MODEL] (int8-qat / int8-ptq: "
                        "quantisation-aware fine-tuning on / off) | ppo (the shipped policy) | "
                        "a trained policy (run folder or .zip)")
    e.add_argument("--seeds", type=_count, default=20, help="held-out seeds per scenario (default 20)")
    e.add_argument("--workers", type=_count, default=None, help="processes (default: one per core)")
    e.add_argument("--env-config", default=None, help="partial YAML over configs/env/default.yaml")
    e.add_argument("--out", default=None, help="results folder (default results/<agent>)")
    e.add_argument("--robustness", action="store_true",
                   help="run the suite in seeded randomised worlds (configs/env/randomized.yaml, seeds 3,000,000+)")
    _model_flags(e)
    e.set_defaults(func=_evaluate)

    x = sub.add_parser("export", help="quantise the policy to int8 C arrays (or --format onnx)")
    x.add_argument("--model", default=None, help="model .zip or run folder (default: the shipped policy)")
    x.add_argument("--out", required=True, help="output folder (e.g. firmware/src/generated)")
    x.add_argument("--format", choices=("c", "onnx"), default="c")
    x.add_argument("--env-config", default=None)
    x.add_argument("--qat", choices=("on", "off"), default=None,
                   help="quantisation-aware fine-tuning through the integer arithmetic (default: "
                        "sonarfollow.export.qat.DEFAULT_QAT)")
    _model_flags(x)
    x.set_defaults(func=_export)

    s = sub.add_parser("ship", help="make a run's best model the shipped default policy")
    s.add_argument("run", help="training run folder")
    _model_flags(s)
    s.set_defaults(func=_ship)


def _add_analysis_commands(sub) -> None:
    """The subcommands of comparisons and studies: compare, int8-check, fidelity, sensitivity, teacher, tune-s-path, sweep."""
    c = sub.add_parser("compare", help="compare training configs' runs on validation seeds, nominal and randomised worlds")
    c.add_argument("groups", nargs="+", metavar="NAME=RUN[,RUN...]", help="a config's runs (folders or .zip)")
    c.add_argument("--seeds", type=int, default=20, help="validation seeds per scenario (default 20)")
    c.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    c.add_argument("--out", default=None, help="write the results as JSON here")
    c.add_argument("--env-config", default=None, help="partial YAML over configs/env/default.yaml (e.g. another observation)")
    _model_flags(c)
    c.set_defaults(func=_compare)

    k = sub.add_parser("int8-check", help="int8 against float, next to how much a perturbation far below one int8 "
                                          "step moves the float policy (validation seeds; exit 1 if int8 is worse)")
    k.add_argument("--model", default=None, help="model .zip or run folder (default: the shipped policy)")
    k.add_argument("--perturbations", type=int, default=6, help="perturbed float copies (default 6)")
    k.add_argument("--seeds", type=int, default=20, help="validation seeds per scenario (default 20, at most 100)")
    _int8_vs_float_flags(k)
    k.set_defaults(func=_int8_check)

    f = sub.add_parser("fidelity", help="int8 (and the firmware) against float, paired on 900 validation episodes per "
                                        "world: PASS or what fails (exit 1)")
    f.add_argument("--model", default=None, help="model .zip or run folder (default: the shipped policy and its header)")
    f.add_argument("--seeds", type=int, default=100, help="validation seeds per scenario (default 100: 900 episodes)")
    f.add_argument("--firmware", action="store_true", help="also the firmware in the loop (simavr; the shipped policy)")
    _int8_vs_float_flags(f)
    f.set_defaults(func=_fidelity)

    v = sub.add_parser("sensitivity", help="the suite with one randomised range at a time: which uncertain "
                                           "parameter costs an agent what (validation seeds)")
    v.add_argument("--agent", default="ppo", help="as for evaluate (default: the shipped policy)")
    v.add_argument("--seeds", type=int, default=20, help="validation seeds per scenario (default 20, at most 100)")
    v.add_argument("--ranges", default=None, help="comma-separated range keys (default: every range "
                                                  "configs/env/randomized.yaml spreads)")
    v.add_argument("--leave-out", action="store_true",
                   help="the complement: every range drawn but one (the whole randomised world is the reference)")
    v.add_argument("--groups", action="store_true",
                   help="two rows instead: the robot's, drive's and floor's ranges together, the sonars' together")
    v.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    v.add_argument("--out", default=None, help="write the results as JSON here")
    v.add_argument("--env-config", default=None, help="partial YAML over configs/env/default.yaml (its configured "
                                                      "world is the reference row)")
    _model_flags(v)
    v.set_defaults(func=_sensitivity)

    h = sub.add_parser("teacher", help="privileged teacher (reads the simulator's truth), control and DAgger student "
                                       "from one policy: what the sonars cost (validation seeds)")
    h.add_argument("--init", default=None, help="the initial policy, asymmetric (default: the shipped one)")
    h.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default 0,1,2)")
    h.add_argument("--steps", type=_count, default=1_500_000, help="PPO steps per fine-tune (default 1.5 M)")
    h.add_argument("--dagger-rounds", type=int, default=8, help="DAgger rounds after the teacher's own (default 8)")
    h.add_argument("--episodes", type=_count, default=90, help="episodes per DAgger round (default 90)")
    h.add_argument("--eval-seeds", type=_count, default=20, help="validation seeds per scenario (default 20)")
    h.add_argument("--config", default=None, help="training YAML: its world, PPO and BC settings (default ppo.yaml)")
    h.add_argument("--out", default="runs/teacher", help="output folder (default runs/teacher)")
    h.add_argument("--workers", type=int, default=None, help="evaluation processes (default: one per core)")
    _model_flags(h)
    h.set_defaults(func=_teacher)

    u = sub.add_parser("tune-s-path", help="tune the S-path baseline's free parameters on validation seeds")
    u.add_argument("--seeds", type=int, default=3, help="validation seeds per scenario")
    u.add_argument("--write", action="store_true", help="write the best into configs/agents/s_path.yaml")
    u.add_argument("--env-config", default=None)
    u.set_defaults(func=_tune_s_path)

    w = sub.add_parser("sweep", help="search training/env config keys on Optuna; workers may share a study")
    w.add_argument("--config", required=True, help="sweep YAML (configs/sweep/*.yaml)")
    w.add_argument("--storage", default=None,
                   help="Optuna RDB URL shared by the workers, e.g. postgresql://user@host/db (psycopg2; "
                        "the password from PGPASSWORD or ~/.pgpass, kept off the command line); default "
                        "$SONARFOLLOW_SWEEP_STORAGE, else sqlite:///<runs-dir>/sweeps.db")
    w.add_argument("--runs-dir", default="runs", help="where the sweep folder sweep__<study>/ goes")
    w.add_argument("--best", default=None, metavar="YAML",
                   help="run no trial: write the best trial's config as a training YAML (and the results)")
    w.set_defaults(func=_sweep)


def _add_tool_commands(sub) -> None:
    """The subcommands of tools: bench, and the robot's serial line (monitor, replay)."""
    b = sub.add_parser("bench", help="env steps/s against the bare pymunk floor and Pendulum-v1")
    b.add_argument("--steps", type=_count, default=5000)
    b.add_argument("--repeats", type=_count, default=5)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--one-process", action="store_true",
                   help="leave out the batched env in two worker processes (time this process only)")
    b.add_argument("--firmware", type=int, default=0, metavar="EPISODES",
                   help="also time this many 30-s episodes of the firmware in the loop (median)")
    b.add_argument("--suite-workers", type=int, nargs="*", default=[], metavar="N",
                   help="also time the firmware agent's whole evaluation suite with each worker count")
    b.set_defaults(func=_bench)

    m = sub.add_parser("monitor", help="live view of the robot's telemetry over its serial line, logged to CSV")
    m.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyACM0 (Uno) or /dev/ttyUSB0 (FTDI)")
    m.add_argument("--baud", type=_count, default=250_000, help="the firmware's telemetry baud (default 250000)")
    m.add_argument("--log", default=None, help="CSV log (default telemetry-<time>.csv here)")
    m.add_argument("--max-lines", type=_count, default=None, help="stop after this many telemetry lines")
    m.set_defaults(func=_monitor)

    y = sub.add_parser("replay", help="check a monitor log's commands against the exported int8 policy, bit for bit")
    y.add_argument("log", help="a CSV log written by sonarfollow monitor")
    y.add_argument("--export", default=None,
                   help="the exported sf_policy_data.h (or its folder) the robot should run "
                        "(default: the shipped one, firmware/sonarfollow/src/generated)")
    y.add_argument("--model", default=None, help="or a trained model (.zip or run folder), quantised now")
    y.add_argument("--env-config", default=None, help="with --model: the env config it was exported with")
    y.add_argument("--plot", default=None, help="plot file (default: the log's name with .png)")
    _model_flags(y)
    y.set_defaults(func=_replay)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sonarfollow", description=__doc__)
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = p.add_subparsers(dest="command", required=True)
    _add_job_commands(sub)
    _add_analysis_commands(sub)
    _add_tool_commands(sub)
    return p


def one_line(exc: BaseException) -> str:
    """An exception as the one line the user sees: its message's first line (the rest, such as
    a build log, behind ``--debug``), prefixed with its type when that is not one of ours."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()] or [type(exc).__name__]
    if not isinstance(exc, (ValueError, RuntimeError, OSError)):  # ConfigError, ModelError, ... are ValueErrors
        lines[0] = f"{type(exc).__name__}: {lines[0]}"
    if len(lines) <= 4 and sum(map(len, lines)) <= 400:  # a config error's few keys: all of them
        return " ".join(lines)
    return lines[0] + " (more with --debug)"


def main(argv: list[str] | None = None) -> int:
    """Every failure ends here as one line on stderr: exit 2 for an error, 130 for Ctrl-C (with
    the command that continues, when the job left one); ``--debug`` adds the traceback."""
    args = build_parser().parse_args(argv)
    try:
        check_models(args)
        return args.func(args)
    except KeyboardInterrupt as exc:  # the job's message, if any, says how to continue
        if args.debug:
            traceback.print_exc()
        print(f"sonarfollow {args.command}: interrupted" + (f"; {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 — one error path for every subcommand
        if args.debug:
            traceback.print_exc()
        print(f"sonarfollow {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
