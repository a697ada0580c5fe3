"""The compiled physics core (``sonarfollow.envs._core``, from ``envs/_core.c``, ``envs/_sonar.c``
and ``envs/_period.c``); everything else is in pyproject.toml. ``pip install -e .`` builds it in
place; so does ``python setup.py build_ext --inplace`` (``make core``)."""

import importlib.util
from pathlib import Path

import numpy
from setuptools import Extension, setup

HERE = Path(__file__).parent
# envs/core.py lists the sources and digests them (stdlib only: loadable before the package is)
_spec = importlib.util.spec_from_file_location("_sf_core_sources", HERE / "envs" / "core.py")
_core_py = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_core_py)

# Bit-exact with the Python reference: no fused multiply-adds, no fast-math reassociation, and
# libm's own sin and cos (no sincos fusion), as Python's math module calls them.
FLAGS = ["-O2", "-std=c11", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos",
         "-fno-builtin-sincos", "-fno-builtin-atan2", "-Wall", "-Wextra", "-Wno-unused-parameter",
         "-Wno-missing-field-initializers", "-Wno-cast-function-type"]

setup(ext_modules=[Extension(
    "sonarfollow.envs._core", [f"envs/{name}" for name in _core_py.SOURCES if name.endswith(".c")],
    depends=[f"envs/{name}" for name in _core_py.SOURCES if name.endswith(".h")],
    # numpy's distributions (libnpyrandom, shipped for extensions): the period draws its noise from
    # the env's own Generator with the functions Generator.standard_normal/random/uniform call
    include_dirs=[numpy.get_include()], library_dirs=[str(Path(numpy.__file__).parent / "random" / "lib")],
    extra_compile_args=FLAGS, libraries=["npyrandom", "m"],
    define_macros=[("SF_CORE_SOURCE_SHA256", f'"{_core_py.source_digest(HERE / "envs")}"')])])
