"""The compiled physics core (``sonarfollow.envs._core``, from ``src/sonarfollow/envs/csrc/``) and
the firmware's sources in the wheel (``sonarfollow/_firmware``); everything else is in
pyproject.toml. ``pip install -e .`` builds the core in place; so does
``python setup.py build_ext --inplace`` (``make core``)."""

import hashlib
import shutil
from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).parent
CSRC = Path("src/sonarfollow/envs/csrc")
SOURCES = sorted(p.name for p in (HERE / CSRC).iterdir() if p.suffix in (".c", ".h"))
# the same digest as sonarfollow.envs.core.source_digest (which refuses a core built from other sources)
_digest = hashlib.sha256()
for name in SOURCES:
    _digest.update((HERE / CSRC / name).read_bytes())

# Bit-exact with the Python reference: no fused multiply-adds, no fast-math reassociation, and
# libm's own sin and cos (no sincos fusion), as Python's math module calls them.
FLAGS = ["-O2", "-std=c11", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos",
         "-fno-builtin-sincos", "-fno-builtin-atan2", "-Wall", "-Wextra", "-Wno-unused-parameter",
         "-Wno-missing-field-initializers", "-Wno-cast-function-type"]

FIRMWARE_SKIP = shutil.ignore_patterns("build-*", "*.log", "harness", "harness-*", "*.o", "*.elf", "*.hex",
                                       "__pycache__", "*.pyc")


class BuildPyWithFirmware(build_py):
    """A wheel carries the firmware's sources (read-only) so that ``sonarfollow run`` builds it."""

    def run(self):
        super().run()
        dest = Path(self.build_lib) / "sonarfollow" / "_firmware"
        if dest.exists():
            shutil.rmtree(dest)
        shutil.copytree(HERE / "firmware", dest, ignore=FIRMWARE_SKIP)


setup(cmdclass={"build_py": BuildPyWithFirmware}, ext_modules=[Extension(
    "sonarfollow.envs._core", [str(CSRC / n) for n in SOURCES if n.endswith(".c")],
    depends=[str(CSRC / n) for n in SOURCES if n.endswith(".h")],
    # numpy's distributions (libnpyrandom, shipped for extensions): the period draws its noise from
    # the env's own Generator with the functions Generator.standard_normal/random/uniform call
    include_dirs=[numpy.get_include()], library_dirs=[str(Path(numpy.__file__).parent / "random" / "lib")],
    extra_compile_args=FLAGS, libraries=["npyrandom", "m"],
    define_macros=[("SF_CORE_SOURCE_SHA256", f'"{_digest.hexdigest()}"')])])
