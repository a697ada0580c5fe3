"""Firmware modules built for the host (ctypes, under UBSan): the integer S-path controller, as
a test oracle against the Python one and in the loop against the AVR build."""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

from sonarfollow.export.ckernel import SRC, UBSAN, WARN, _compile


class CSPath:
    """The firmware's integer S-path controller (``sf_spath.c``) built for the host, with
    UBSan (a signed overflow aborts) unless ``sanitize`` is off. One instance holds the
    controller's state: :meth:`reset`, then :meth:`step` once per control period."""

    def __init__(self, sanitize: bool = True):
        self._dir = tempfile.TemporaryDirectory(prefix="sfspath-")
        target = Path(self._dir.name) / "libsfspath.so"
        flags = WARN + (UBSAN if sanitize else ["-O2"])
        self.lib = ctypes.CDLL(str(_compile([*flags, "-shared", "-fPIC", f"-I{SRC}", str(SRC / "sf_spath.c")], target)))
        self.lib.sf_spath_step.argtypes = [ctypes.c_uint16, ctypes.c_uint16, ctypes.POINTER(ctypes.c_int16)]
        self.lib.sf_triangulate.argtypes = [ctypes.c_int32, ctypes.c_int32,
                                            ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_int32)]
        self.lib.sf_triangulate.restype = ctypes.c_uint8
        self._pwm = (ctypes.c_int16 * 2)()
        self.reset()

    def reset(self) -> None:
        self.lib.sf_spath_reset()

    def step(self, ticks_left: int, ticks_right: int) -> tuple[int, int]:
        """PWM (left, right) in [−255, 255] for one period's readings (0 = no echo)."""
        self.lib.sf_spath_step(ticks_left, ticks_right, self._pwm)
        return self._pwm[0], self._pwm[1]

    def triangulate(self, d_left: int, d_right: int) -> tuple[int, int] | None:
        """``sf_triangulate`` on ranges in the controller's sub-millimetre unit."""
        fwd, lat = ctypes.c_int32(), ctypes.c_int32()
        ok = self.lib.sf_triangulate(d_left, d_right, ctypes.byref(fwd), ctypes.byref(lat))
        return (fwd.value, lat.value) if ok else None
