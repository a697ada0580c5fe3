"""Where things are: the package's own data, the firmware sources, and where runs are written.

The one place that knows the layout. In a source checkout (``src/sonarfollow`` two levels under
the repository) the firmware is the checkout's ``firmware/``; installed from a wheel it is the
copy the wheel carries (``sonarfollow/_firmware``, read-only). Runs go under the working
directory, never into the package.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""``src/sonarfollow`` (or ``site-packages/sonarfollow``)."""

CONFIG_DIR = PACKAGE_DIR / "configs"
POLICY_DIR = PACKAGE_DIR / "policies"


def _checkout() -> Path | None:
    root = PACKAGE_DIR.parents[1]
    if PACKAGE_DIR.parent.name == "src" and (root / "pyproject.toml").is_file() and (root / "firmware").is_dir():
        return root
    return None


CHECKOUT = _checkout()
"""The source checkout this package runs from, or None when it is installed from a wheel."""

FIRMWARE_DIR = CHECKOUT / "firmware" if CHECKOUT else PACKAGE_DIR / "_firmware"
GENERATED_DIR = FIRMWARE_DIR / "sonarfollow" / "src" / "generated"
def _build_dir() -> Path:
    if CHECKOUT is not None:
        return FIRMWARE_DIR
    import hashlib
    import os

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    key = hashlib.sha1(str(PACKAGE_DIR).encode()).hexdigest()[:10]  # one per installed copy
    return cache / "sonarfollow" / f"firmware-{key}"


FIRMWARE_BUILD_DIR = _build_dir()
"""Where the default firmware build and the simavr harness go: the checkout's ``firmware/``, or
for an installed package a cache folder of the user's (its own copy of the sources stays as
installed)."""
SHIPPED_REPORT_DIR = CHECKOUT / "docs" / "experiments" / "shipped-policy" if CHECKOUT else None
"""The evaluations made for the shipped policy (evidence: in the checkout's docs, not the wheel)."""


def runs_dir() -> Path:
    """Where a run folder goes by default: ``runs/`` under the working directory."""
    return Path.cwd() / "runs"


def shown(p: Path) -> str:
    """``p`` relative to the checkout (or the package) when it lies inside, else as given."""
    for base in (CHECKOUT, PACKAGE_DIR):
        if base is not None and p.is_relative_to(base):
            return str(p.relative_to(base))
    return str(p)


def require_checkout(what: str) -> Path:
    """The checkout, or a clear error: ``what`` writes source files, which an installed package
    must not have rewritten under it."""
    if CHECKOUT is None:
        raise RuntimeError(f"{what} writes into the source tree; run it from a checkout of sonarfollow "
                           f"(pip install -e .), not from an installed wheel ({PACKAGE_DIR})")
    return CHECKOUT
