"""Build and call the int8 policy kernel on the host (ctypes, or a sanitizer test binary)."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from sonarfollow.common.paths import FIRMWARE_DIR
from sonarfollow.export.cgen import HEADER_NAME, render_header
from sonarfollow.export.quantize import QuantModel

FIRMWARE = FIRMWARE_DIR
SRC = FIRMWARE / "sonarfollow" / "src"
HOST = FIRMWARE / "host"
WARN = ["-std=c11", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Werror"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1"]
UBSAN = ["-fsanitize=undefined", "-fno-sanitize-recover=all", "-g", "-O1"]


def compiler() -> str:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no host C compiler (cc/gcc) on PATH")
    return cc


def write_header(q: QuantModel, directory: Path) -> Path:
    path = directory / HEADER_NAME
    path.write_text(render_header(q, "sonarfollow (host kernel build)", q.source_digest, "<in memory>"))
    return path


def build(q: QuantModel, out: Path, kind: str = "shared", sanitize: bool = False, writable_model: bool = False,
          header: str | None = None) -> Path:
    """Compile the kernel with ``q``'s generated header (or the given header text): ``kind`` is
    "shared" or "cli"; ``writable_model`` builds the model arrays writable with the byte
    accessor of the corruption sweep (``sf_policy_cli sweep``)."""
    out.mkdir(parents=True, exist_ok=True)
    if header is None:
        write_header(q, out)
    else:
        (out / HEADER_NAME).write_text(header)
    srcs = [SRC / "sf_mlp.c", SRC / "sf_policy.c", HOST / "sf_batch.c"]
    flags = WARN + (SANITIZE if sanitize else ["-O2"])
    if writable_model:
        flags = flags + ["-DSF_HOST_TEST", "-DSF_MODEL_CONST="]
    if kind == "shared":
        target, extra = out / "libsfpolicy.so", ["-shared", "-fPIC"]
    else:
        target, extra = out / "sf_policy_cli", []
        srcs.append(HOST / "sf_policy_cli.c")
    return _compile([*flags, *extra, f"-I{out}", f"-I{SRC}", *map(str, srcs)], target)


def _compile(args: list[str], target: Path) -> Path:
    cmd = [compiler(), *args, "-o", str(target)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"compiling {target.name} failed:\n{' '.join(cmd)}\n{res.stderr}")
    return target


class CKernel:
    """The compiled C kernel as a batch function: int inputs (N, n_in) → int16 outputs (N, 2)."""

    def __init__(self, q: QuantModel):
        self.q = q
        self._dir = tempfile.TemporaryDirectory(prefix="sfkernel-")
        self.lib = ctypes.CDLL(str(build(q, Path(self._dir.name))))
        fn = self.lib.sf_policy_run_batch
        fn.restype = ctypes.c_int32
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint8, ctypes.c_uint8]
        self._fn = fn
        self.n_in, self.n_out = q.sizes[0], q.sizes[-1]

    def run(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=np.int16)
        out = np.zeros((len(x), self.n_out), dtype=np.int16)
        rc = self._fn(x.ctypes.data, out.ctypes.data, len(x), self.n_in, self.n_out)
        if rc != 0:
            raise RuntimeError(f"C kernel returned {rc}")
        return out.astype(np.int64)


def run_cli(binary: Path, x: np.ndarray, n_out: int = 2) -> np.ndarray:
    """Feed inputs through the test binary (e.g. the sanitizer build)."""
    data = np.ascontiguousarray(x, dtype="<i2").tobytes()
    res = subprocess.run([str(binary)], input=data, capture_output=True)
    if res.returncode != 0:
        raise RuntimeError(f"{binary.name} exited {res.returncode}: {res.stderr.decode(errors='replace')}")
    return np.frombuffer(res.stdout, dtype="<i2").reshape(-1, n_out).astype(np.int64)
