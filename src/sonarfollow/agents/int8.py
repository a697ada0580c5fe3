"""The quantised policy as an agent on the host: the NumPy integer reference or the compiled C
kernel, fed the firmware's integer inputs."""

from __future__ import annotations

import numpy as np

from sonarfollow.contract import PWM_MAX, ObservationSpec
from sonarfollow.export.actor import fold_normalisation, load_actor, resolve_model
from sonarfollow.export.ckernel import CKernel
from sonarfollow.export.export import quantize_model
from sonarfollow.export.quantize import QuantModel, forward_int


class Int8Agent:
    """The quantised policy on the host: the env's observation → integer inputs → the integer
    reference (or the compiled C kernel) → PWM → duty."""

    def __init__(self, q: QuantModel, runner=None, name: str = "int8"):
        self.q = q
        self.runner = runner or (lambda x: forward_int(q, x))
        self.name = name

    @classmethod
    def from_model(cls, spec: str | None, env_cfg, kernel: str = "numpy", qat: bool | str | None = None,
                   quant_model: QuantModel | None = None, **_) -> "Int8Agent":
        """The model quantised as the export does (``qat``: the same option and default,
        :func:`~sonarfollow.export.export.quantize_model`), or ``quant_model`` as given (what
        the evaluation's parent process quantised once for its workers)."""
        if kernel not in ("numpy", "c"):
            raise ValueError(f"int8 kernel {kernel!r}: numpy or c")
        q = quant_model
        if q is None:
            path = resolve_model(spec)
            q = quantize_model(fold_normalisation(load_actor(path)), env_cfg, path, qat)[0]
        if q.inputs.signature() != ObservationSpec.from_env(env_cfg).signature():
            raise ValueError("the quantised model's observation differs from the env config's")
        runner = None
        if kernel == "c":
            runner = CKernel(q).run
        return cls(q, runner, name=f"int8-{kernel}")

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = self.q.inputs.ints_from_obs(obs)
        pwm = self.runner(x)[0]
        return (pwm / PWM_MAX).astype(np.float32)
