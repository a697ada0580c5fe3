"""The robot's I/O contract: generated headers in sync, the Python input state machine equal to
the firmware's C one, and an observation variant with an extra input end to end."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from sonarfollow import contract
from sonarfollow.codegen import headers as codegen
from sonarfollow.contract import BOARDS, InputState, ObservationSpec, Pin
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.cgen import render_features
from sonarfollow.export.ckernel import SRC, WARN, _compile

ASAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1"]


def test_generated_headers_are_what_the_contract_makes():
    assert codegen.check() == [], "regenerate with: python -m sonarfollow.codegen --write"


def test_check_fails_loudly_on_a_hand_edit(tmp_path, monkeypatch):
    hdr = tmp_path / "sf_contract.h"
    real = codegen.headers()
    monkeypatch.setattr(codegen, "headers", lambda: {hdr: real[codegen.GENERATED_DIR / "sf_contract.h"]})
    hdr.write_text(real[codegen.GENERATED_DIR / "sf_contract.h"].replace("SF_MAX_TICKS 5800u", "SF_MAX_TICKS 5801u"))
    assert codegen.check() != []
    assert codegen.write() == [hdr] and codegen.check() == []


@pytest.mark.slow
def test_firmware_build_refuses_stale_headers(tmp_path):
    """`make -C firmware` runs the check first: a stale header stops the build with its name."""
    from sonarfollow.agents.firmware_agent import FIRMWARE_DIR

    target = codegen.GENERATED_DIR / "sf_contract.h"
    original = target.read_text()
    try:
        target.write_text(original.replace("SF_CONTROL_PERIOD_MS 60u", "SF_CONTROL_PERIOD_MS 61u"))
        res = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"PYTHON={sys.executable}", "contract"], capture_output=True, text=True)
        assert res.returncode != 0 and "sf_contract.h" in res.stderr
    finally:
        target.write_text(original)


def test_every_shared_constant_comes_from_the_configs():
    cfg = load_env_config(overrides={"timing": {"control_period_s": 0.08, "physics_dt_s": 0.02},
                                     "sonar": {"max_range_m": 3.0}})
    text = codegen.render_contract_header(cfg)
    assert "#define SF_CONTROL_PERIOD_MS 80u" in text and "#define SF_SECOND_SONAR_MS 40u" in text
    assert "#define SF_MAX_TICKS 4350u" in text  # 3 m at 58 µs/cm in 4 µs ticks


def test_board_pins_and_ports():
    uno = BOARDS["uno"]
    assert [p.arduino for p in uno.trig + uno.echo] == [4, 6, 5, 7]
    assert (Pin(12).port, Pin(12).bit) == ("B", 4) and (Pin(5).port, Pin(5).bit) == ("D", 5)
    with pytest.raises(ValueError, match="different ports"):
        dataclasses.replace(uno, echo=(Pin(9), Pin(7))).check()


def test_timing_the_firmware_cannot_schedule_is_refused():
    cfg = load_env_config(overrides={"timing": {"control_period_s": 0.0625, "physics_dt_s": 0.003125}})
    with pytest.raises(ValueError, match="whole number of ms"):
        contract.Timing.from_env(cfg)


def test_env_observation_is_the_contract_layout():
    cfg = load_env_config(overrides={"observation": {"features": ["ranges", "prev_duty", "since_echo", "last_range"]}})
    env = SonarFollowEnv(cfg)
    spec = env.obs_spec
    assert spec.names[:2] == ["range_l_0", "range_r_0"] and spec.names[-2:] == ["last_range_l", "last_range_r"]
    obs, _ = env.reset(seed=0)
    assert obs.shape == (spec.n,) and env.observation_space.contains(obs)
    # the env's observation maps onto the firmware's integers exactly
    ints = spec.ints_from_obs(obs)
    np.testing.assert_array_equal(spec.ints_from_obs(ints * spec.int_scales()), ints)


INPUTS_DRIVER_C = r'''
#include <stdio.h>
#include "sf_inputs.h"
int main(void) {
    sf_inputs_t st; unsigned tl, tr; int pl, pr;
    sf_inputs_reset(&st, %d);
    while (scanf("%%u %%u %%d %%d", &tl, &tr, &pl, &pr) == 4) {
        int16_t prev[2] = {(int16_t)pl, (int16_t)pr}, in[SF_OBS_N]; uint8_t n = 0;
        sf_inputs_push(&st, (uint16_t)tl, (uint16_t)tr, %d);
#define X(kind, side, lag, raw_max, gain) in[n++] = kind(&st, prev, side, lag, raw_max, gain);
        SF_OBS_FEATURES(X)
        for (uint8_t i = 0; i < n; i++) printf("%%d ", in[i]);
        printf("\n");
    }
    return 0;
}
'''


def inputs_driver_c(max_ticks: int) -> str:
    """A tiny stdin/stdout program around sf_inputs.c: per line "ticks_l ticks_r prev_l prev_r" in,
    the policy header's inputs (its SF_OBS_FEATURES X-macro) out."""
    return INPUTS_DRIVER_C % (max_ticks, max_ticks)


def run_inputs_driver(exe, spec, rng, n: int, echo_prob: float) -> np.ndarray:
    """Random readings and previous commands through the driver program and through the Python
    input state: the two must give the same integers; returns the driver's."""
    steps = []
    for _ in range(n):
        ticks = [int(rng.integers(1, spec.max_ticks + 300)) if rng.random() < echo_prob else 0 for _ in range(2)]
        steps.append((*ticks, *rng.integers(-255, 256, 2).tolist()))
    res = subprocess.run([str(exe)], input="\n".join(" ".join(map(str, s)) for s in steps) + "\n",
                         capture_output=True, text=True, check=True)
    got = np.array([list(map(int, line.split())) for line in res.stdout.splitlines()])
    st = InputState(spec)
    want = []
    for tl, tr, pl, pr in steps:
        st.push((tl, tr))
        want.append(st.firmware_inputs((pl, pr))[0])
    np.testing.assert_array_equal(got, np.array(want))
    return got


@pytest.fixture(scope="module")
def c_inputs(tmp_path_factory):
    """sf_inputs.c for the host under ASan/UBSan, driven by a tiny stdin/stdout program."""
    import ctypes

    d = tmp_path_factory.mktemp("inputs")
    spec = ObservationSpec.from_env(load_env_config(overrides={
        "observation": {"features": ["ranges", "prev_duty", "since_echo", "last_range"], "history": 4,
                        "echo_memory_periods": 20}}))
    (d / "sf_policy_data.h").write_text("\n".join(["#define SF_POLICY_N_IN %d" % spec.n, *render_features(spec), ""]))
    main = d / "main.c"
    main.write_text(inputs_driver_c(spec.max_ticks))
    exe = _compile([*WARN, "-Wno-sign-conversion", "-Wno-conversion", *ASAN, f"-I{d}", f"-I{SRC}",
                    str(SRC / "sf_inputs.c"), str(main)], d / "inputs")
    del ctypes
    return spec, exe


def test_c_inputs_equal_the_python_input_state(c_inputs):
    spec, exe = c_inputs
    got = run_inputs_driver(exe, spec, np.random.default_rng(0), 3000, echo_prob=0.6)  # long silences saturate
    assert (got[:, spec.index("since_echo_l")] == 20 * spec.features[spec.index("since_echo_l")].gain).any()


def test_contract_cli():
    res = subprocess.run([sys.executable, "-m", "sonarfollow.codegen", "--check"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
