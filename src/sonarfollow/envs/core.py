"""Which physics core runs: the compiled one (``sonarfollow.envs._core``, built from ``csrc/``
by ``setup.py``) or the Python reference (``robot.PyCore``, ``SonarPair.cast_from``).
Both give the same results bit for bit (``tests/envs/test_core.py``, ``test_golden.py``).

``SONARFOLLOW_CORE``: ``auto`` (default) the compiled core if it is built from the sources in
this tree, else the Python reference with one warning; ``compiled`` the compiled core or an
ImportError saying how to build it; ``python`` the Python reference, silently.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

CSRC = Path(__file__).resolve().parent / "csrc"
"""The compiled core's sources: every .c and .h here, read in name order for their digest."""


def sources(folder: Path = CSRC) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix in (".c", ".h"))


def source_digest(folder: Path = CSRC) -> str:
    """sha256 over the sources, in order (what setup.py bakes into the build)."""
    h = hashlib.sha256()
    for name in sources(folder):
        h.update((folder / name).read_bytes())
    return h.hexdigest()


CORE_ENV = "SONARFOLLOW_CORE"
CHOICES = ("auto", "compiled", "python")


def _load_compiled():
    """The compiled core, or None and why not: not built (``pip install -e .`` or ``make core``
    builds it), or built from other sources than those beside this file (stale: rebuild)."""
    try:
        from sonarfollow.envs import _core
    except ImportError as exc:
        return None, f"not built ({exc})"
    if CSRC.is_dir() and source_digest() != _core.SOURCE_SHA256:
        return None, f"stale: {_core.__file__} was built from other sources than {CSRC} holds (rebuild: make core)"
    return _core, None


compiled, ERROR = _load_compiled()
_warned = False


def choice() -> str:
    """Which core the world gets (``robot.make_core``, ``SonarPair``), from ``SONARFOLLOW_CORE``:
    ``compiled`` or ``python``; the first fallback to the reference warns once per process."""
    global _warned
    want = os.environ.get(CORE_ENV, "auto").strip().lower() or "auto"
    if want not in CHOICES:
        raise ValueError(f"{CORE_ENV}={want!r}: expected one of {', '.join(CHOICES)}")
    if want == "python":
        return "python"
    if compiled is None:
        if want == "compiled":
            raise ImportError(f"{CORE_ENV}=compiled but the compiled core sonarfollow.envs._core is "
                              f"{ERROR}; build it with `make core` (or `pip install -e .`)")
        if not _warned:
            _warned = True
            warnings.warn(f"sonarfollow.envs._core is {ERROR}: the physics step and the sonar run in their "
                          f"Python reference (the same trajectories, about 2.4x slower); `make core` builds it, "
                          f"{CORE_ENV}=python silences this", RuntimeWarning, stacklevel=3)
        return "python"
    return "compiled"


