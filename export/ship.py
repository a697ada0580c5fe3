"""``sonarfollow ship``: make a training run's best model the shipped default policy, with its
``record.json`` (strict JSON, ``sonarfollow.jsonio``: a metric never reached or undefined is
``null``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import yaml

from sonarfollow.contract import GENERATED_DIR
from sonarfollow.export.actor import DEFAULT_MODEL, resolve_model
from sonarfollow.export.export import export_c
from sonarfollow.jsonio import read_json, write_json


def ship(run_dir: str | Path) -> Path:
    """Make a training run's best model the shipped default: copy it with a record of how it
    was made (config, commit, seed, training time, suite metrics) and re-export the firmware's
    header from it."""
    run = Path(run_dir)
    model = resolve_model(run)
    for need in ("meta.json", "config.yaml"):  # everything read before anything is replaced
        if not (run / need).is_file():
            raise FileNotFoundError(f"{run}: not a training run folder (no {need})")
    meta = read_json(run / "meta.json")
    final = meta.get("final")  # the run's own report: under the pipeline's stage names, as below
    if final is not None:
        final = {"baseline": final["s-path"], "evaluate": final["ppo"]}
    dest = DEFAULT_MODEL.parent
    dest.mkdir(parents=True, exist_ok=True)
    tmp = dest / "policy.zip.tmp"
    shutil.copyfile(model, tmp)
    tmp.replace(DEFAULT_MODEL)
    record = {"source_run": str(run), "model": model.name, "commit": meta.get("commit"), "seed": meta.get("seed"),
              "train_seconds": meta.get("train_seconds"), "steps": meta.get("steps"),
              "best_step": meta.get("best_step"), "final_suite": final,
              "config": yaml.safe_load((run / "config.yaml").read_text())}
    stages = run.parent / "stages.json"  # trained by `sonarfollow run`: its evaluations too
    if stages.is_file():
        st = read_json(stages)
        record["final_suite"] = {k: v["result"]["overall"] for k, v in st.items() if "overall" in v.get("result", {})}
        if "seeds" in st:  # a record of every seed trained beside the shipped one
            record["all_seeds"] = st["seeds"]["result"]
            record["training"] = st["train"]["result"].get("seeds")
    write_json(dest / "record.json", record)
    # the run's config beside the model, as in a run folder: what QAT reads the training world from
    tmp = dest / "config.yaml.tmp"
    shutil.copyfile(run / "config.yaml", tmp)
    tmp.replace(dest / "config.yaml")
    export_c(DEFAULT_MODEL, GENERATED_DIR)
    return DEFAULT_MODEL
