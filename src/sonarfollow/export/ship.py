"""``sonarfollow ship``: make a training run's best model the shipped default policy, with its
``record.json`` (strict JSON, ``sonarfollow.common.jsonio``: a metric never reached or undefined is
``null``)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import yaml

from sonarfollow.common.paths import GENERATED_DIR, SHIPPED_REPORT_DIR as SHIPPED_REPORT, require_checkout
from sonarfollow.export.actor import DEFAULT_MODEL, resolve_model
from sonarfollow.export.cgen import HEADER_NAME
from sonarfollow.export.export import ExportError, build_c_export, write_atomic
from sonarfollow.common.jsonio import dumps, read_json
from sonarfollow.common.runstate import require_finished


def ship(run_dir: str | Path, allow_unfinished: bool = False) -> tuple[Path, Path | None]:
    """Make a training run's best model the shipped default: copy it with a record of how it
    was made (config, commit, seed, training time, suite metrics) and re-export the firmware's
    header from it. Returns the shipped model's path and where the old report went (or None).

    An error leaves the old set: the export is made from the run's own files first, so a model
    the Uno cannot hold (or any other export error) changes nothing; then the model, its record,
    its config and the header with its JSON replace the old set as one unit
    (:func:`~sonarfollow.export.export.write_atomic`). The model and config are read once; a
    run still writing them (a training under way) is refused. The shipped report
    (``docs/experiments/shipped-policy/``: the evaluations made for the policy shipped before,
    which nothing regenerates in place) is moved aside to ``shipped-policy.before-<its model's
    sha256[:8]>/``, not left to describe a policy that is no longer the one shipped. Shipping
    writes into the source tree: it runs from a checkout, not from an installed wheel.

    A run whose training did not finish (its ``meta.json`` status: running, killed?, failed,
    interrupted; ``sonarfollow.common.runstate``) is refused unless ``allow_unfinished``: its
    ``best_model.zip`` may be the step-0 model or a periodic best its finalists never confirmed."""
    require_checkout("sonarfollow ship")
    run = Path(run_dir)
    model = resolve_model(run)
    for need in ("meta.json", "config.yaml"):  # everything read before anything is replaced
        if not (run / need).is_file():
            raise FileNotFoundError(f"{run}: not a training run folder (no {need})")
    require_finished(run, allow_unfinished)
    meta = read_json(run / "meta.json")
    final = meta.get("final")  # the run's own report: under the pipeline's stage names, as below
    if final is not None:
        final = {"baseline": final["s-path"], "evaluate": final["ppo"]}
    model_bytes, config_text = model.read_bytes(), (run / "config.yaml").read_text()
    record = {"source_run": str(run), "model": model.name, "commit": meta.get("commit"), "seed": meta.get("seed"),
              "train_seconds": meta.get("train_seconds"), "steps": meta.get("steps"),
              "best_step": meta.get("best_step"), "final_suite": final, "config": yaml.safe_load(config_text)}
    stages = run.parent / "stages.json"  # trained by `sonarfollow run`: its evaluations too
    if stages.is_file():
        st = read_json(stages)
        record["final_suite"] = {k: v["result"]["overall"] for k, v in st.items() if "overall" in v.get("result", {})}
        if "seeds" in st:  # a record of every seed trained beside the shipped one
            record["all_seeds"] = st["seeds"]["result"]
            record["training"] = st["train"]["result"].get("seeds")
    # the run's config.yaml is beside its model: QAT fine-tunes in the training world it names,
    # as it will beside the shipped copy (the same bytes)
    _, header, export_meta = build_c_export(model, shown_as=DEFAULT_MODEL)
    if (export_meta["model_sha256"] != hashlib.sha256(model_bytes).hexdigest()
            or (run / "config.yaml").read_text() != config_text):
        raise ExportError(f"{run}: its model or config.yaml changed while it was being shipped (a training "
                          "still running?); nothing was replaced")
    dest = DEFAULT_MODEL.parent
    old_sha = hashlib.sha256(DEFAULT_MODEL.read_bytes()).hexdigest()[:8] if DEFAULT_MODEL.is_file() else "none"
    write_atomic({DEFAULT_MODEL: model_bytes, dest / "record.json": dumps(record), dest / "config.yaml": config_text,
                  GENERATED_DIR / HEADER_NAME: header, GENERATED_DIR / "policy.json": dumps(export_meta)})
    report, moved = SHIPPED_REPORT, None
    if report is not None and report.is_dir() and old_sha != export_meta["model_sha256"][:8]:
        moved = report.with_name(f"{report.name}.before-{old_sha}")
        if moved.exists():
            raise ExportError(f"shipped {DEFAULT_MODEL}, but {report} (the previous policy's) could not be moved "
                              f"aside: {moved} exists")
        os.replace(report, moved)
    return DEFAULT_MODEL, moved
