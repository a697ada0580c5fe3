"""Adding a stateless derived input is an edit of the contract alone: in a copy of the package
and firmware, one more ``register(FeatureKind(...))`` in ``contract/features.py`` (the left
reading minus the right one), then ``python -m sonarfollow.codegen --write``; the env serves it
from both physics cores bit for bit, and the firmware's C computes the same integers as the
Python input state."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sonarfollow.common.paths import FIRMWARE_DIR, PACKAGE_DIR
from tests.test_contract import INPUTS_DRIVER_C

pytestmark = pytest.mark.slow

NEW_KIND = '''
register(FeatureKind("RANGE_DIFF", "range_diff", (Term("hist", side_coef=0), Term("hist", side_coef=0, offset=1, coef=-1)),
                     "ticks", -1.0, 1.0, "range difference / max range",
                     "the left reading minus the right one, in ticks / max_ticks", "range_diff", sample="signed",
                     sides=(0,)))
'''

CHECK = r'''
import os, subprocess, sys
import numpy as np
from sonarfollow.contract import KINDS, InputState, ObservationSpec
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.cgen import render_features
from sonarfollow.export.ckernel import SRC, WARN, _compile

assert "RANGE_DIFF" in KINDS
cfg = load_env_config(overrides={"observation": {"features": ["ranges", "range_diff", "prev_duty"], "history": 2}})
envs = {}
for kind in ("compiled", "python"):
    os.environ["SONARFOLLOW_CORE"] = kind
    envs[kind] = SonarFollowEnv(cfg)
assert envs["compiled"]._consts is not None and envs["python"]._consts is None
spec = envs["compiled"].obs_spec
j = spec.index("range_diff")
rng = np.random.default_rng(0)
obs = {k: e.reset(seed=3, options={"scenario": "s_curve"})[0] for k, e in envs.items()}
for step in range(150):
    a = rng.uniform(-1, 1, 2).astype(np.float32)
    obs = {k: e.step(a)[0] for k, e in envs.items()}
    assert obs["compiled"].tobytes() == obs["python"].tobytes(), step
    st = envs["python"].inputs
    assert obs["python"][j] == np.float32((st.hist[0] - st.hist[1]) / spec.max_ticks)
assert envs["python"].observation_space.contains(obs["python"])

# the firmware's input builder, on the host, against the Python input state
d = sys.argv[1]
with open(f"{d}/sf_policy_data.h", "w") as f:
    f.write("\n".join(["#define SF_POLICY_N_IN %d" % spec.n, *render_features(spec), ""]))
with open(f"{d}/main.c", "w") as f:
    f.write(open(f"{d}/driver.c").read() % (spec.max_ticks, spec.max_ticks))
exe = _compile([*WARN, "-Wno-sign-conversion", "-Wno-conversion", f"-I{d}", f"-I{SRC}", str(SRC / "sf_inputs.c"),
                f"{d}/main.c"], __import__("pathlib").Path(d) / "inputs")
from tests.test_contract import run_inputs_driver

got = run_inputs_driver(exe, spec, rng, 2000, echo_prob=0.7)
assert (got[:, j] < 0).any() and (got[:, j] > 0).any()
print("ok")
'''


def test_a_new_stateless_input_is_one_edit_of_the_contract(tmp_path):
    root = tmp_path / "checkout"
    shutil.copytree(PACKAGE_DIR, root / "src" / "sonarfollow", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(FIRMWARE_DIR, root / "firmware", ignore=shutil.ignore_patterns("build-*", "harness*", "*.log"))
    shutil.copy(FIRMWARE_DIR.parent / "pyproject.toml", root / "pyproject.toml")
    features = root / "src" / "sonarfollow" / "contract" / "features.py"
    text = features.read_text()
    marker = "# (a new kind of input:"
    assert marker in text
    features.write_text(text.replace(marker, NEW_KIND + "\n" + marker))  # the one edit
    # the copy's package first; the repository's tests for their shared driver
    env = {**os.environ, "PYTHONPATH": f"{root / 'src'}{os.pathsep}{FIRMWARE_DIR.parent}"}
    res = subprocess.run([sys.executable, "-m", "sonarfollow.codegen", "--write"], cwd=root, env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    generated = (root / "firmware" / "sonarfollow" / "src" / "generated" / "sf_features.h").read_text()
    assert "#define SF_FEAT_RANGE_DIFF(" in generated
    assert "`range_diff`" in (root / "docs" / "reference" / "inputs.md").read_text()
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "driver.c").write_text(INPUTS_DRIVER_C)  # test_contract's driver of sf_inputs.c
    res = subprocess.run([sys.executable, "-c", CHECK, str(tmp_path / "build")], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stdout[-2000:] + res.stderr[-3000:]
