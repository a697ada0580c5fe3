"""``sonarfollow run``: baseline → train → evaluate → export → int8 → firmware → in the loop →
report, each stage cached on a hash of its inputs.

Stages write into one run folder (default ``runs/run__<config>[__quick]``). A stage whose
inputs (config, upstream artifacts, relevant sources) hash as before and whose outputs exist is
skipped. A failing stage stops the run with the stage's name, the reason, and the command that
reruns just that stage. ``stages.json`` holds each finished stage's key, time and result, in
strict JSON (``sonarfollow.common.jsonio``: a metric never reached or undefined is ``null``).
"""

from __future__ import annotations

import hashlib
import json
import math
import shlex
import shutil
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import yaml
from pydantic import Field

from sonarfollow.common.paths import FIRMWARE_DIR, PACKAGE_DIR, runs_dir, shown
from sonarfollow.common.config import CONFIG_DIR, ConfigError, config_path, StrictModel, deep_merge, read_yaml, validate
from sonarfollow.envs.config import EnvConfig, load_env_config
from sonarfollow.common.jsonio import read_json, write_json

DEFAULT_RUN_CONFIG = CONFIG_DIR / "run" / "default.yaml"
SOURCE_S_PATH = CONFIG_DIR / "agents" / "s_path_source.yaml"

# What each stage's result depends on besides its config and upstream artifacts: the sources
# (folders are hashed file by file), so that a change to the physics or a controller reruns
# what it changes and nothing else.
WORLD = ["contract", "common/config.py", "envs", "configs/env"]
EVALUATION = ["evaluation/evaluate.py", "agents/registry.py"]
STAGE_SOURCES = {
    "baseline": [*WORLD, *EVALUATION, "agents/s_path.py", "configs/agents"],
    "oracle": [*WORLD, *EVALUATION, "agents/s_path.py", "agents/oracle.py", "configs/agents"],
    "train": [*WORLD, *EVALUATION, "training/train.py", "evaluation/score.py", "agents/asymmetric.py", "agents/ppo.py",
              "agents/s_path.py",
              "configs/agents", "export/actor.py",
              "configs/train/ppo.yaml"],  # the base every partial training config is merged over
    "evaluate": [*WORLD, *EVALUATION, "agents/ppo.py", "export/actor.py"],
    "export": [*WORLD, "export"],
    "int8": [*WORLD, *EVALUATION, "export", "agents/int8.py", FIRMWARE_DIR / "sonarfollow/src/sf_mlp.c",
             FIRMWARE_DIR / "sonarfollow/src/sf_mlp.h"],
    "firmware": ["contract", FIRMWARE_DIR / "sonarfollow", FIRMWARE_DIR / "Makefile", FIRMWARE_DIR / "arduino.mk"],
    "loop": [*WORLD, *EVALUATION, "agents/firmware_agent.py", FIRMWARE_DIR / "sim/harness.c"],
}
STAGE_SOURCES["robustness"] = sorted({p for k in ("baseline", "oracle", "evaluate", "int8", "loop") for p in STAGE_SOURCES[k]}, key=str)
STAGE_SOURCES["seeds"] = sorted(set(STAGE_SOURCES["evaluate"]) | set(STAGE_SOURCES["int8"]), key=str)


class QuickConfig(StrictModel):
    seeds: int = Field(ge=1)
    episode_duration_s: float = Field(gt=0)
    train: dict[str, Any]


class RunConfig(StrictModel):
    train_config: str
    env_config: Optional[str] = None
    seeds: int = Field(ge=1)
    train_seeds: tuple[int, ...] = Field(default=(0,), min_length=1)
    """Training seeds: each is trained, the best on its validation score goes on to export and
    the firmware, and every one is evaluated on the suite (the multi-seed table)."""
    from_shipped: bool
    workers: Optional[int] = Field(default=None, ge=1)
    qat: Optional[bool] = None
    """Quantisation-aware fine-tuning for the export and every int8 evaluation (null: the
    default, ``sonarfollow.export.qat.DEFAULT_QAT``)."""
    quick: QuickConfig


class StageError(RuntimeError):
    pass


BUILT_SUFFIXES = (".so", ".pyd", ".pyc", ".o")
"""Build products inside source folders (the compiled physics core): their sources are hashed,
and a rebuild with another compiler must not rerun stages whose results it cannot change."""


def _hash(*parts: Any) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, Path):
            if p.is_dir():
                for f in sorted(p.rglob("*")):
                    if (f.is_file() and "__pycache__" not in f.parts and not f.name.startswith(".")
                            and f.suffix not in BUILT_SUFFIXES):
                        h.update(str(f.relative_to(p)).encode())
                        h.update(f.read_bytes())
            elif p.exists():
                h.update(p.read_bytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


@dataclass
class Stage:
    name: str
    title: str
    inputs: Callable[[], list]
    run: Callable[[], dict]
    outputs: Callable[[], list[Path]]


class Pipeline:
    def __init__(self, config: str | Path | None = None, quick: bool = False, out: str | Path | None = None,
                 from_shipped: bool | None = None):
        path = Path(config or DEFAULT_RUN_CONFIG)
        self.config_path, self.out = path, out
        self.cfg = validate(RunConfig, read_yaml(path), str(path))
        self.quick = quick
        self.from_shipped = self.cfg.from_shipped if from_shipped is None else from_shipped
        name = f"run__{path.stem}" + ("__quick" if quick else "") + ("__shipped" if self.from_shipped else "")
        self.dir = Path(out or runs_dir() / name).resolve()  # absolute: the firmware build runs in firmware/
        self.dir.mkdir(parents=True, exist_ok=True)
        self.seeds = self.cfg.quick.seeds if quick else self.cfg.seeds
        overrides = {"episode": {"duration_s": self.cfg.quick.episode_duration_s}} if quick else None
        self.env_cfg: EnvConfig = load_env_config(self._path(self.cfg.env_config), overrides)
        self.train_cfg_path = self._path(self.cfg.train_config)
        if not self.train_cfg_path.is_file():
            raise ConfigError(f"train_config not found: {self.train_cfg_path}")
        self.state_path = self.dir / "stages.json"
        self.state = read_json(self.state_path) if self.state_path.exists() else {}
        self.source_root = PACKAGE_DIR
        """Where the sources in STAGE_SOURCES are read from (the package itself; the firmware's are absolute)."""
        self.env_json = self.env_cfg.model_dump(mode="json")
        self.export_dir = self.dir / "export"
        self.fw_dir = self.dir / "firmware"
        self.stages = self._stages()

    @staticmethod
    def _path(p: str | None) -> Path | None:
        if p is None:
            return None
        q = Path(p)
        return q if q.is_absolute() else config_path(q)

    # -- helpers ------------------------------------------------------------------------------
    def _eval(self, spec: str, label: str, robustness: bool = False, **agent_kw) -> dict:
        from sonarfollow.evaluation.evaluate import firmware_stats, run_suite, write_results
        from sonarfollow.envs.robustness import robust_config

        eps = run_suite(spec, self.env_cfg, self.seeds, self.cfg.workers, agent_kw, desc=f"evaluate {label}",
                        robustness=robustness)
        by = write_results(eps, self.dir / "eval" / label, label,
                           robust_config(self.env_cfg) if robustness else self.env_cfg)
        summary = {"overall": by["overall"], "by_scenario": by}
        fw = firmware_stats(eps)
        if fw:
            summary["firmware"] = fw
        return summary

    @property
    def model(self) -> Path:
        if self.from_shipped:
            from sonarfollow.export.actor import DEFAULT_MODEL

            return DEFAULT_MODEL
        return self.dir / "train" / "best_model.zip"

    # -- the stages ---------------------------------------------------------------------------
    def _sources(self, stage: str) -> list:
        """(name, digest) of each source a stage's result depends on (STAGE_SOURCES)."""
        return [(p if isinstance(p, str) else shown(p), _hash(self.source_root / p)) for p in STAGE_SOURCES[stage]]

    def _stages(self) -> list[Stage]:
        """The stages in order: name, title, what the result depends on, the work, its outputs."""
        env, seeds, src = self.env_json, self.seeds, self._sources
        header, elf = self.export_dir / "sf_policy_data.h", self.fw_dir / "policy" / "sonarfollow.elf"
        metrics = lambda label: lambda: [self.dir / "eval" / label / "metrics.json"]  # noqa: E731
        trained = (lambda: {"shipped": str(self.model)}) if self.from_shipped else self._run_train
        return [
            Stage("baseline", "evaluate the S-path baseline", lambda: [env, seeds, *src("baseline")],
                  self._run_baseline, metrics("s-path")),
            Stage("baseline-source", "evaluate the S-path with the source's parameters",
                  lambda: [env, seeds, *src("baseline")], self._run_baseline_source, metrics("s-path-source")),
            Stage("oracle", "evaluate the privileged oracle", lambda: [env, seeds, *src("oracle")], self._run_oracle,
                  metrics("oracle")),
            Stage("train", "train PPO", lambda: ["shipped" if self.from_shipped else self.train_cfg_path, env, self.quick,
                                                list(self.cfg.train_seeds),
                                                *([] if self.from_shipped else src("train"))],
                  trained, lambda: [self.model]),
            Stage("evaluate", "evaluate the float policy", lambda: [self.model, env, seeds, *src("evaluate")],
                  self._run_evaluate_float, metrics("ppo-float")),
            Stage("export", "quantise to int8 and export C", lambda: [self.model, env, self.cfg.qat, *src("export")],
                  self._run_export, lambda: [header]),
            Stage("int8", "evaluate the exported int8 model through the C kernel",
                  lambda: [header, env, seeds, *src("int8")], self._run_evaluate_int8, metrics("int8-host")),
            *([] if self.from_shipped else [
                Stage("seeds", "evaluate every training seed (float and int8)",
                      lambda: [self.dir / "train_runs", env, seeds, self.cfg.qat, *src("seeds")], self._run_every_seed,
                      lambda: [self.dir / "train_runs"])]),
            Stage("firmware", "build the firmware", lambda: [header, *src("firmware")], self._run_firmware,
                  lambda: [elf]),
            Stage("loop", "firmware binary in the loop (simavr)", lambda: [elf, env, seeds, *src("loop")],
                  self._run_in_the_loop, metrics("firmware")),
            Stage("robustness", "every controller in randomised worlds (the robustness suite)",
                  lambda: [self.model, header, elf, env, seeds, *src("robustness")], self._run_robustness,
                  lambda: [self.dir / "eval" / "robustness"]),
        ]

    # -- the stages' work ---------------------------------------------------------------------
    def _run_baseline(self) -> dict:
        return self._eval("s-path", "s-path")

    def _run_baseline_source(self) -> dict:
        return self._eval(f"s-path:{SOURCE_S_PATH}", "s-path-source")

    def _run_oracle(self) -> dict:
        return self._eval("oracle", "oracle")

    def _run_train(self) -> dict:
        from sonarfollow.training.train import load_configs, train as do_train

        overrides = self.cfg.quick.train if self.quick else {}
        if self.cfg.env_config or self.quick:
            env_yaml = self.dir / "env_override.yaml"
            env_yaml.write_text(yaml.safe_dump(self.env_json))
            overrides = deep_merge(overrides, {"env_config": str(env_yaml)})
        # every seed's configs read once, before any work: a bad one fails here, and files edited
        # while the stage runs do not reach its later seeds
        configs = {seed: load_configs(self.train_cfg_path, deep_merge(overrides, {"seed": seed}))
                   for seed in self.cfg.train_seeds}
        runs = {}
        for seed in self.cfg.train_seeds:
            tmp = self.dir / "train.partial"
            shutil.rmtree(tmp, ignore_errors=True)
            run_dir = do_train(self.train_cfg_path, runs_dir=tmp, final_eval=False, configs=configs[seed])
            final = self.dir / "train_runs" / f"seed{seed}"
            shutil.rmtree(final, ignore_errors=True)
            final.parent.mkdir(exist_ok=True)
            run_dir.rename(final)
            shutil.rmtree(tmp, ignore_errors=True)
            meta = read_json(final / "meta.json")
            runs[seed] = {"train_seconds": meta["train_seconds"], "steps": meta["steps"], "curve": meta["curve"],
                          "best_step": meta.get("best_step"), "best_score": meta.get("best_score"),
                          "run": str(final)}
        # the best on its validation score goes on (never the suite's figures)
        chosen = max(runs, key=lambda k: runs[k]["best_score"] if runs[k]["best_score"] is not None else -math.inf)
        link = self.dir / "train"
        if link.is_symlink() or link.exists():
            link.unlink() if link.is_symlink() else shutil.rmtree(link)
        link.symlink_to(Path("train_runs") / f"seed{chosen}")
        return {**runs[chosen], "chosen_seed": chosen, "seeds": {str(k): v for k, v in runs.items()}}

    def _run_evaluate_float(self) -> dict:
        return self._eval(str(self.model), "ppo-float")

    def _run_export(self) -> dict:
        from sonarfollow.export.export import export_c

        meta = export_c(self.model, self.export_dir, self._path(self.cfg.env_config) if self.cfg.env_config else None,
                        qat=self.cfg.qat)
        return {k: meta[k] for k in ("sizes", "flash_bytes", "sram_bytes", "error_rollouts", "error_random",
                                     "model_sha256")}

    def _run_exported(self) -> dict:
        """The model the export stage wrote, read back from its header (what is flashed), not
        quantised again."""
        from sonarfollow.export.cgen import load_header_model

        return {"kernel": "c", "quant_model": load_header_model(self.export_dir / "sf_policy_data.h")}

    def _run_evaluate_int8(self) -> dict:
        return self._eval(f"int8:{self.model}", "int8-host", **self._run_exported())

    def _run_every_seed(self) -> dict:
        """The suite for every training seed's model, float and int8 (the chosen one's
        figures are the evaluate and int8 stages'). The other seeds are not exported: their
        int8 model is the export's own quantisation (``quantize_model``) held in memory, the
        model a header of theirs would hold."""
        chosen = self.state["train"]["result"]["chosen_seed"]
        out = {str(chosen): {"float": self.state["evaluate"]["result"]["overall"],
                             "int8": self.state["int8"]["result"]["overall"]}}
        for seed in self.cfg.train_seeds:
            if seed == chosen:
                continue
            model = self.dir / "train_runs" / f"seed{seed}" / "best_model.zip"
            out[str(seed)] = {"float": self._eval(str(model), f"seed{seed}/ppo-float")["overall"],
                              "int8": self._eval(f"int8:{model}", f"seed{seed}/int8-host", kernel="c",
                                                 qat=self.cfg.qat)["overall"]}
        return {"chosen_seed": chosen, "per_seed": out}

    def _run_firmware(self) -> dict:
        res = {}
        for ctrl in ("policy", "spath"):
            build = self.fw_dir / ctrl
            args = ["make", "-C", str(FIRMWARE_DIR), f"BUILD={build}", f"CONTROLLER={ctrl}",
                    f"PYTHON={sys.executable}"]  # the contract check runs in this very Python
            if ctrl == "policy":
                args.append(f"POLICY={self.export_dir / 'sf_policy_data.h'}")
            p = subprocess.run(args, capture_output=True, text=True)
            if p.returncode != 0:
                out = (p.stdout[-1500:] + p.stderr[-1500:]).strip()
                why = next((l for l in reversed(out.splitlines()) if l and not l.startswith("make")), "no output")
                raise StageError(f"firmware build ({ctrl}) failed: {why}\n{out}")
            line = [l for l in p.stdout.splitlines() if "static SRAM" in l][-1]
            flash, sram = int(line.split("flash ")[1].split()[0]), int(line.split("SRAM ")[1].split()[0])
            res[ctrl] = {"flash_bytes": flash, "sram_bytes": sram, "elf": str(build / "sonarfollow.elf")}
        return res

    def _run_robustness(self) -> dict:
        """Every controller again, in seeded randomised worlds (the robustness suite)."""
        elf = self.fw_dir / "policy" / "sonarfollow.elf"
        out, split = {}, {}
        for key, spec, kw in (("baseline", "s-path", {}), ("oracle", "oracle", {}), ("evaluate", str(self.model), {}),
                              ("int8", f"int8:{self.model}", self._run_exported()), ("loop", "firmware", {"elf": str(elf)})):
            by = self._eval(spec, f"robustness/{key}", robustness=True, **kw)["by_scenario"]
            out[key] = by["overall"]
            split[key] = {k: by[k] for k in ("feasible", "infeasible") if k in by}  # a leader outran its robot
        if any(split.values()):
            out["feasibility"] = split
        return out

    def _run_in_the_loop(self) -> dict:
        elf = self.fw_dir / "policy" / "sonarfollow.elf"
        return self._eval("firmware", "firmware", elf=str(elf))

    # -- running ------------------------------------------------------------------------------
    def command(self, stage: str | None = None) -> str:
        """The ``sonarfollow run`` command line that runs this pipeline again (or one stage)."""
        parts = ["sonarfollow run"]
        if self.config_path != DEFAULT_RUN_CONFIG:
            parts.append(f"--config {shlex.quote(str(self.config_path))}")
        if self.quick:
            parts.append("--quick")
        if self.from_shipped and not self.cfg.from_shipped:
            parts.append("--from-shipped")
        if self.out is not None:
            parts.append(f"--out {shlex.quote(str(self.out))}")
        if stage is not None:
            parts.append(f"--stage {stage}")
        return " ".join(parts)

    def run(self, only: str | None = None) -> Path:
        names = [s.name for s in self.stages]
        if only is not None and only not in names:
            raise ConfigError(f"unknown stage {only!r}; stages: {', '.join(names)}")
        t_all = time.time()
        for i, st in enumerate(self.stages, 1):
            if only is not None and st.name != only:
                continue
            key = _hash(*st.inputs())
            prev = self.state.get(st.name)
            if only is None and prev and prev["key"] == key and all(p.exists() for p in st.outputs()):
                print(f"[{i}/{len(self.stages)}] {st.title}: unchanged, skipped")
                continue
            print(f"[{i}/{len(self.stages)}] {st.title} ...", flush=True)
            t0 = time.time()
            try:
                result = st.run()
            except KeyboardInterrupt:
                raise KeyboardInterrupt(f"in stage '{st.name}'; continue with: {self.command()} "
                                        f"(finished stages are skipped)") from None
            except Exception as exc:  # noqa: BLE001 — every failure is reported the same way
                detail, _, more = "".join(traceback.format_exception_only(type(exc), exc)).strip().partition("\n")
                raise StageError(f"stage '{st.name}' ({st.title}) failed: {detail}; rerun just this stage: "
                                 f"{self.command(st.name)}" + (f"\n{more}" if more else "")) from exc
            self.state[st.name] = {"key": key, "seconds": round(time.time() - t0, 1), "result": result}
            write_json(self.state_path, self.state, default=str)
            print(f"[{i}/{len(self.stages)}] {st.title}: done in {time.time() - t0:.0f} s — {_outcome(st.name, result)}")
        from sonarfollow.evaluation.report import write_report

        report = write_report(self)
        print(f"report: {report}  (whole run {time.time() - t_all:.0f} s)")
        return report


def _outcome(name: str, r: dict) -> str:
    if "overall" in r:
        o = r["overall"]
        return (f"tracking error p50 {o['track_err_median_m']:.3f} m, left behind {100 * o['left_behind_rate']:.0f} %, "
                f"collisions {100 * o['collision_rate']:.0f} %, echo lost {100 * o['lost_rate']:.0f} %")
    if name == "train":
        return f"{r.get('steps', 0)} steps in {r.get('train_seconds', 0):.0f} s" if "steps" in r else "shipped policy"
    if name == "export":
        return f"{' -> '.join(map(str, r['sizes']))}, {r['flash_bytes']} B flash"
    if name == "firmware":
        return ", ".join(f"{k}: {v['flash_bytes']} B flash / {v['sram_bytes']} B SRAM" for k, v in r.items())
    return "ok"
