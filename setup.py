"""The compiled physics core (``sonarfollow.envs._core``, from ``envs/_core.c``); everything else
is in pyproject.toml. ``pip install -e .`` builds it in place; so does
``python setup.py build_ext --inplace`` (``make core``)."""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "envs/_core.c"
# Bit-exact with the Python reference: no fused multiply-adds, no fast-math reassociation, and
# libm's own sin and cos (no sincos fusion), as Python's math module calls them.
FLAGS = ["-O2", "-std=c11", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos",
         "-fno-builtin-sincos", "-Wall", "-Wextra", "-Wno-unused-parameter", "-Wno-missing-field-initializers"]
digest = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(ext_modules=[Extension(
    "sonarfollow.envs._core", [SOURCE], extra_compile_args=FLAGS, libraries=["m"],
    define_macros=[("SF_CORE_SOURCE_SHA256", f'"{digest}"')])])
