"""``sonarfollow export``: the trained actor as an int8 C header for the Uno, or as ONNX.

Everything is computed and checked in memory first (architecture, quantisation, the Uno's
budget); files are then written to temporaries and renamed into place, so a refusal or a
failure leaves nothing half-written.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from sonarfollow.contract import PWM_MAX, UNO, ObservationSpec
from sonarfollow.envs.config import load_env_config
from sonarfollow.export.actor import ActorMLP, ModelError, fold_normalisation, load_actor, resolve_model
from sonarfollow.export.cgen import HEADER_NAME, model_bytes, render_header
from sonarfollow.export.qat import quantize_with_qat, resolve_qat, training_env_config
from sonarfollow.export.quantize import QuantModel, calibration_observations, forward_int, model_to_dict, quantize
from sonarfollow.common.jsonio import check_output_dir, dumps
from sonarfollow.common.paths import PACKAGE_DIR

POLICY_FLASH_BUDGET_B = UNO.policy_flash_budget_b
"""Flash the model data may take: a quarter of the Uno, leaving room for the firmware."""
POLICY_SRAM_BUDGET_B = UNO.policy_sram_budget_b
"""SRAM the inference buffers may take on the stack: an eighth of the Uno."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_budget(q: QuantModel) -> None:
    flash, sram = model_bytes(q), q.sram_bytes()
    if flash > POLICY_FLASH_BUDGET_B:
        raise ModelError(f"the model needs {flash} B of flash; the Uno budget for the policy is "
                         f"{POLICY_FLASH_BUDGET_B} B (of {UNO.flash_b} B): train a smaller actor")
    if sram > POLICY_SRAM_BUDGET_B:
        raise ModelError(f"the model needs {sram} B of SRAM for inference; the Uno budget is "
                         f"{POLICY_SRAM_BUDGET_B} B (of {UNO.sram_b} B)")


def action_error(actor: ActorMLP, q: QuantModel, obs: np.ndarray) -> dict[str, float]:
    """Float vs int8 duty error over observations (duty units, [−1, 1])."""
    f = actor.act(obs)
    i = forward_int(q, q.inputs.ints_from_obs(obs)) / PWM_MAX
    err = np.abs(f - i)
    return {"max": float(err.max()), "mean": float(err.mean()), "n": int(len(obs))}


class ExportError(ValueError):
    """The export's output folder cannot take the files (a file, below a file, read-only)."""


def _file_mode() -> int:
    """0666 under the process umask (0644 with the usual 022), as ``open()`` would create."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_atomic(files: dict[Path, str | bytes]) -> None:
    """Write the files as one unit: every temporary is written first, beside its target, and
    only when all are complete are they renamed into place, so a failure while writing leaves
    the previous set (header and its JSON) untouched, never a mix of old and new."""
    staged: list[tuple[str, Path]] = []
    mode = _file_mode()
    try:
        for path, content in files.items():
            folder = path.parent
            if folder.exists() and not folder.is_dir():
                raise ExportError(f"output folder {folder} is a file")
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except (FileExistsError, NotADirectoryError):
                raise ExportError(f"output folder {folder} cannot be made: a part of its path is a file") from None
            except OSError as exc:
                raise ExportError(f"output folder {folder} cannot be made: {exc.strerror}") from None
            try:
                fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.")
            except OSError as exc:
                raise ExportError(f"cannot write in output folder {folder}: {exc.strerror}") from None
            staged.append((tmp, path))
            with os.fdopen(fd, "wb") as fh:
                fh.write(content.encode() if isinstance(content, str) else content)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, mode)
        for _, path in staged:
            if path.is_dir() or (path.exists() and not path.is_file()):
                raise ExportError(f"cannot replace {path}: it is not a regular file")
        _swap(staged)
    except BaseException:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        raise


def _swap(staged: list[tuple[str, Path]]) -> None:
    """Rename every staged file over its target; if one rename fails (or anything interrupts
    the renames, a KeyboardInterrupt included), the ones done are undone from hard-linked copies
    of the old files, so the set stays the old one. (A power loss in the middle is not covered:
    the renames are not one atomic step.)"""
    backups: list[tuple[Path, Path | None]] = []
    done: list[tuple[Path, Path | None]] = []
    try:
        for tmp, path in staged:
            old = None
            if path.exists():
                old = path.with_name(f".{path.name}.old")
                old.unlink(missing_ok=True)
                os.link(path, old)
            backups.append((path, old))
            os.replace(tmp, path)
            done.append((path, old))
    except BaseException as exc:
        failed = path
        for path, old in done:
            if old is not None and old.exists():
                os.replace(old, path)
            elif old is None:
                path.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise ExportError(f"cannot replace {failed}: {exc.strerror}; the previous files are kept") from None
        raise
    finally:
        for _, old in backups:
            if old is not None:
                old.unlink(missing_ok=True)


def quantize_model(actor: ActorMLP, env_cfg, model_path: Path | None = None, qat: bool | str | None = None,
                   log=None) -> tuple[QuantModel, np.ndarray, dict | None]:
    """The export's quantisation of ``actor`` for ``env_cfg``'s observation: post-training
    (calibrated on the float policy's rollouts in ``env_cfg``, clip-point search), or with
    ``qat`` (default :data:`~sonarfollow.export.qat.DEFAULT_QAT`) fine-tuned through the integer
    arithmetic in the env config the model was trained with (export/qat.py). Returns the model,
    the calibration observations and the QAT record (None without)."""
    spec = ObservationSpec.from_env(env_cfg)
    if not resolve_qat(qat):
        calib = calibration_observations(actor, env_cfg)
        return quantize(actor, spec, calib), calib, None
    train_env = training_env_config(model_path, env_cfg)
    q, res = quantize_with_qat(actor, spec, train_env, log=log)
    record = {"train_env_randomized": bool(train_env.randomization.enabled), "variant": res.variant,
              "selection": res.selection, "best_round": res.best_round, "rounds": res.history,
              "config": res.config, "tuned_actor_digest": res.actor.digest()}
    return q, calibration_observations(actor, env_cfg), record


def build_c_export(model: str | Path | None = None, env_config: str | None = None, qat: bool | str | None = None,
                   shown_as: str | Path | None = None):
    """Quantise and render, all in memory: (QuantModel, header text, metadata). ``qat``: see
    :func:`quantize_model`. ``shown_as``: the model's path as the header and the metadata name
    it (default: its own; ``ship`` exports a run's model under the path it is shipped to)."""
    path = resolve_model(model)
    actor = fold_normalisation(load_actor(path))  # VecNormalize statistics into the first layer
    env_cfg = load_env_config(env_config)
    q, calib, qat_record = quantize_model(actor, env_cfg, path, qat)
    check_budget(q)
    sha = _sha256(path)
    root = PACKAGE_DIR
    named = Path(shown_as) if shown_as is not None else path
    shown = named.resolve().relative_to(root) if named.resolve().is_relative_to(root) else named
    header = render_header(q, "sonarfollow export", sha, str(shown))
    meta = {
        "model": str(shown), "model_sha256": sha, "actor_digest": actor.digest(), "sizes": q.sizes,
        "flash_bytes": model_bytes(q), "sram_bytes": q.sram_bytes(), "act_scales": q.act_scales,
        "max_ticks": q.inputs.max_ticks, "inputs": q.inputs.names, "inputs_signature": q.inputs.signature(),
        "error_rollouts": action_error(actor, q, calib),
        "error_random": action_error(actor, q, q.inputs.random_observations(10_000, 0)),
        "qat": qat_record,
        "int8_model": model_to_dict(q),  # weights only: the header is rendered from exactly this
    }
    return q, header, meta


def _check_folder(folder: Path) -> None:
    """Refuse, before any work (QAT fine-tunes for minutes), an output folder that cannot be
    written: a file, a path through a file, or a read-only place."""
    try:
        check_output_dir(folder, "output folder")
    except OSError as exc:
        raise ExportError(str(exc)) from None


def export_c(model: str | Path | None, out_dir: str | Path, env_config: str | None = None,
             qat: bool | str | None = None) -> dict:
    out = Path(out_dir)
    _check_folder(out)
    q, header, meta = build_c_export(model, env_config, qat)
    write_atomic({out / HEADER_NAME: header, out / "policy.json": dumps(meta)})
    return meta


def export_onnx(model: str | Path | None, out_dir: str | Path) -> dict:
    import torch

    out = Path(out_dir)
    _check_folder(out)
    path = resolve_model(model)
    actor = fold_normalisation(load_actor(path))
    layers: list[torch.nn.Module] = []
    for i, (w, b) in enumerate(zip(actor.weights, actor.biases)):
        lin = torch.nn.Linear(w.shape[1], w.shape[0])
        lin.weight.data = torch.as_tensor(w)
        lin.bias.data = torch.as_tensor(b)
        layers.append(lin)
        if i < len(actor.weights) - 1:
            layers.append(torch.nn.ReLU() if actor.activation == "relu" else torch.nn.Tanh())
    layers.append(torch.nn.Hardtanh(-1.0, 1.0))
    net = torch.nn.Sequential(*layers).eval()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp) / "policy.onnx"
        torch.onnx.export(net, torch.zeros(1, actor.sizes[0]), str(tmp_path), input_names=["obs"],
                          output_names=["duty"], dynamic_axes={"obs": {0: "batch"}, "duty": {0: "batch"}},
                          dynamo=False)
        err = check_onnx(tmp_path, actor)
        data = tmp_path.read_bytes()
    meta = {"model": str(path), "model_sha256": _sha256(path), "onnx_max_abs_error": err}
    write_atomic({out / "policy.onnx": data, out / "policy_onnx.json": dumps(meta)})
    return meta


def check_onnx(path: Path, actor: ActorMLP, n: int = 1000) -> float:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).uniform(-1, 1, (n, actor.sizes[0])).astype(np.float32)
    got = sess.run(None, {"obs": x})[0]
    err = float(np.abs(got - actor.act(x)).max())
    if err > 1e-5:
        raise ModelError(f"the ONNX export disagrees with the actor by {err}")
    return err


def main(model: str | None, out: str, fmt: str, env_config: str | None, qat: str | None = None) -> int:
    if fmt == "onnx":
        if qat is not None and resolve_qat(qat):
            raise ValueError("--qat applies to the int8 C export; the ONNX export is the float actor")
        meta = export_onnx(model, out)
        print(f"wrote {out}/policy.onnx (onnxruntime max |error| {meta['onnx_max_abs_error']:.2e})")
        return 0
    meta = export_c(model, out, env_config, qat)
    er, ed = meta["error_rollouts"], meta["error_random"]
    print(f"wrote {out}/{HEADER_NAME} and policy.json: layers {' -> '.join(map(str, meta['sizes']))}, "
          f"{meta['flash_bytes']} B flash, {meta['sram_bytes']} B SRAM buffers")
    if meta["qat"] is not None:
        qat = meta["qat"]
        chosen = ", ".join(f"{k} {v['quality']:.3f}" for k, v in qat["selection"].items())
        print(f"quantisation-aware fine-tuning: {qat['variant']}, best round {qat['best_round']} of "
              f"{len(qat['rounds']) - 1}" + (f" (closed-loop quality: {chosen})" if chosen else ""))
    print(f"float vs int8 duty error: rollouts ({er['n']}) max {er['max']:.4f} mean {er['mean']:.5f}; "
          f"random ({ed['n']}) max {ed['max']:.4f} mean {ed['mean']:.5f}")
    return 0
