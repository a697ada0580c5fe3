"""The package as a user installs it: a wheel (not the checkout) that holds what it needs and no
evidence, runs from any folder, writes only there, and builds the firmware it carries."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.slow, pytest.mark.firmware]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel built from this checkout, installed into a folder of its own (its deps are the
    venv's); returns (wheel, site folder)."""
    d = tmp_path_factory.mktemp("wheel")
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(d / "dist")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]
    wheel = next((d / "dist").glob("sonarfollow-*.whl"))
    site = d / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]
    return wheel, site


def _files(site: Path) -> set[str]:
    return {str(p.relative_to(site)) for p in site.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def _run(site: Path, cwd: Path, *code: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site), "SONARFOLLOW_CORE": "compiled", "XDG_CACHE_HOME": str(cwd / "cache")}
    res = subprocess.run([sys.executable, "-c", "\n".join(code)], cwd=cwd, env=env, capture_output=True, text=True)
    if check:
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return res


def test_the_wheel_holds_the_package_and_no_evidence(installed):
    wheel, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    assert "sonarfollow/policies/default/policy.zip" in names and "sonarfollow/configs/env/default.yaml" in names
    assert "sonarfollow/_firmware/sonarfollow/src/generated/sf_policy_data.h" in names
    assert any(n.startswith("sonarfollow/envs/_core") for n in names)
    assert not [n for n in names if n.startswith(("tests/", "sonarfollow/tests/", "setup", "sonarfollow/setup"))]
    assert not [n for n in names if n.endswith((".png", ".md")) or (n.endswith(".json") and "sensitivity" in n)
                or "/report/" in n]
    assert wheel.stat().st_size < 1_000_000


def test_the_installed_package_runs_from_any_folder_and_writes_only_there(installed, tmp_path):
    _, site = installed
    before = _files(site)
    _run(site, tmp_path,
         "import sonarfollow, sys",
         f"assert sonarfollow.__file__.startswith({str(site)!r}), sonarfollow.__file__",
         "from sonarfollow.common import paths",
         "assert paths.CHECKOUT is None and paths.FIRMWARE_DIR.name == '_firmware'",
         "from sonarfollow.cli import main",
         "sys.exit(main(['evaluate', '--agent', 's-path', '--seeds', '1', '--workers', '1', '--out', 'results/s-path']))")
    assert (tmp_path / "results" / "s-path" / "metrics.json").is_file()
    # the shipped configs by their names, from a folder that has none
    _run(site, tmp_path, "from sonarfollow.envs.config import load_env_config",
         "assert load_env_config('configs/env/randomized.yaml').randomization.enabled")
    # the firmware headers it carries are what its contract generates; rewriting them is refused
    _run(site, tmp_path, "import sys", "from sonarfollow.codegen.headers import main", "sys.exit(main(['--check']))")
    res = _run(site, tmp_path, "import sys", "from sonarfollow.codegen.headers import main",
               "sys.exit(main(['--write']))", check=False)
    assert res.returncode != 0 and "from a checkout" in res.stderr
    assert _files(site) == before  # nothing written into the installed package


def test_the_installed_package_builds_the_firmware_it_carries(installed, tmp_path):
    _, site = installed
    before = _files(site)
    firmware = site / "sonarfollow" / "_firmware"
    env = {**os.environ, "PYTHONPATH": str(site)}
    res = subprocess.run(["make", "-C", str(firmware), f"BUILD={tmp_path / 'build'}", f"PYTHON={sys.executable}"],
                         env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert (tmp_path / "build" / "sonarfollow.elf").is_file()
    # the firmware in the loop: its default build and the simavr harness go to the user's cache
    _run(site, tmp_path, "import sys", "from sonarfollow.cli import main",
         "sys.exit(main(['evaluate', '--agent', 'firmware', '--seeds', '1', '--workers', '1', '--out', 'fw']))")
    assert (tmp_path / "fw" / "metrics.json").is_file()
    assert list((tmp_path / "cache" / "sonarfollow").glob("firmware-*/sim/harness-uno"))
    assert _files(site) == before
