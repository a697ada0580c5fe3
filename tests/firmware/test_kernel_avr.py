"""The int8 kernel's AVR assembly on the simulated ATmega328P: bit for bit the NumPy reference
for every row-group and loop path; the boot self-test on the chip catches corrupted model bytes;
the boot line's model CRC is computed on the device; the reset cause survives a bootloader."""

import re
import shutil

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import run_episode
from sonarfollow.agents.firmware_agent import FirmwareAgent
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.export.avrbench import build_bench, random_inputs, random_model, run_elf, symbol_file_bytes
from sonarfollow.export.cgen import model_crc32
from sonarfollow.export.quantize import forward_int
from tests.firmware.conftest import make_firmware

pytestmark = pytest.mark.skipif(shutil.which("simavr") is None, reason="no simavr")

# 4-row groups with even and odd inputs (the int16 loop takes two an iteration) and, in uint8
# layers (four an iteration), every n_in mod 4: 16, 32 (0), 1 (of (1, 7)), 6 (of (6, 10)), 31 (3:
# the shift sweep below); 2- and 1-row groups, one and two hidden layers, 8 and 16 inputs
SHAPES = [(8, (16, 16)), (16, (32, 32)), (8, (17, 3)), (16, (5,)), (8, (1, 7)), (8, (6, 10))]


@pytest.mark.parametrize("n_in,hidden", SHAPES)
def test_avr_kernel_is_bit_exact_with_the_reference(n_in, hidden, tmp_path):
    q = random_model(n_in, hidden, seed=n_in + sum(hidden))
    x = random_inputs(q, 400, seed=7)
    x[:3] = 0  # and the extremes: all zero, every input at its most negative and at its largest
    x[3:5] = q.inputs.extreme_ints()
    ref = forward_int(q, x)
    r = run_elf(build_bench(q, x, tmp_path), len(x))
    assert r.selftest == 0
    np.testing.assert_array_equal(r.outputs, ref)
    assert len(np.unique(ref)) > 20  # not all saturated
    macs = sum(l.w.size for l in q.layers)
    print(f"{n_in}->{hidden}->2: {int(np.median(r.cycles))} cycles, {np.median(r.cycles) / macs:.2f} per MAC")


@pytest.mark.parametrize("hidden", [(), (5,), (5, 6)])
def test_avr_pwm_layers_of_every_row_group_are_bit_exact(hidden, tmp_path):
    """An output (PWM) layer of 7 rows (a 4-, a 2- and a 1-row group; the firmware's have 2):
    the int16 layer alone, after one uint8 layer (a C entry) and at the end of the chain."""
    from sonarfollow.export.quantize import QLayer, QuantModel

    base = random_model(8, hidden or (4,), seed=3)
    rng = np.random.default_rng(len(hidden))
    a = 8 if not hidden else hidden[-1]
    w = rng.integers(-127, 128, (7, a))
    last = QLayer(w.astype(np.int8), rng.integers(-3000, 3000, 7).astype(np.int32),
                  np.array([5, 6, 7, 8, 9, 10, 3] if hidden else [12, 13, 14, 15, 16, 17, 18], np.uint8), -255, 255)
    q = QuantModel((base.layers[:-1] if hidden else []) + [last], base.inputs, [], "pwm groups")
    q.golden_in = base.inputs.random_ints(4, 1)
    q.golden_out = forward_int(q, q.golden_in)
    x = random_inputs(q, 200, seed=2)
    ref = forward_int(q, x)
    r = run_elf(build_bench(q, x, tmp_path), len(x), 7)
    assert r.selftest == 0
    np.testing.assert_array_equal(r.outputs, ref)
    assert len(np.unique(ref)) > 50 and (np.abs(ref) < 255).mean() > 0.3  # mostly inside the range


def test_corrupted_model_bytes_fail_the_self_test_on_the_chip(tmp_path):
    """A sample of single-byte corruptions written into the ELF (flash arrays and the layer
    table's initial values): each makes sf_policy_selftest() return SF_ERR_CRC (-3)."""
    q = random_model(8, (16, 16))
    x = random_inputs(q, 1)
    elf = build_bench(q, x, tmp_path / "ok")
    syms = symbol_file_bytes(elf)
    names = [n for n in syms if re.fullmatch(r"sf_(w\d|r\d|golden_in|golden_out|layers)", n)]
    assert len(names) == 9
    data = elf.read_bytes()
    rng = np.random.default_rng(0)
    tried = 0
    for name in names:
        off, size = syms[name]
        picks = [4, 5] if name == "sf_layers" else rng.choice(size, 4, replace=False)  # n_in, n_out of layer 0
        for i in picks:
            bad = bytearray(data)
            bad[off + int(i)] ^= 0x01
            path = tmp_path / f"bad-{name}-{i}.elf"
            path.write_bytes(bytes(bad))
            r = run_elf(path, 1)
            assert r.selftest == -3, f"{name}[{i}] corrupted: self-test returned {r.selftest}"
            tried += 1
    assert tried >= 30


@pytest.fixture(scope="module")
def firmware_short():
    return load_env_config(overrides={"episode": {"duration_s": 1.5}})


def test_boot_line_prints_the_crc_computed_on_the_device(harness, policy_export, policy_elf, firmware_short):
    q, _ = policy_export
    env = SonarFollowEnv(firmware_short)
    agent = FirmwareAgent(env.cfg, elf=policy_elf)
    run_episode(agent, env, "cruise", 0)
    agent.close()
    assert f"model={model_crc32(q):08x} selftest=ok" in agent.boot


def test_one_weight_off_by_one_in_flash_is_refused(harness, policy_export, policy_elf, firmware_short, tmp_path):
    """The issue's case: sf_w1[4] + 1 booted selftest=ok with the golden vectors alone."""
    q, _ = policy_export
    syms = symbol_file_bytes(policy_elf)
    off, _ = syms["sf_w1"]
    bad = bytearray(policy_elf.read_bytes())
    bad[off + 4] = (bad[off + 4] + 1) & 0xFF
    elf = tmp_path / "bad.elf"
    elf.write_bytes(bytes(bad))
    env = SonarFollowEnv(firmware_short)
    agent = FirmwareAgent(env.cfg, elf=elf)
    ep = run_episode(agent, env, "cruise", 0)
    agent.close()
    assert "selftest=FAIL(crc)" in agent.boot
    assert f"model={model_crc32(q):08x}" not in agent.boot  # the device's CRC of what it holds
    assert all(t.pwm == (0, 0) and t.mode == 4 for t in agent.telemetry)
    assert max(abs(v) for v in ep.trace["dl"] + ep.trace["dr"]) == 0


def test_watchdog_reset_is_known_behind_a_bootloader(harness, tmp_path):
    """MCUSR cleared before the sketch runs, as the Uno's bootloader does: power-on cannot be
    told (reset=unknown(bootloader)); the watchdog reset still can, by its .noinit marker."""
    elf = make_firmware(tmp_path / "hang", "EXTRA_DEFS=-DSF_TEST_HANG_AT_PERIOD=20 -DSF_TEST_CLEAR_MCUSR")
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 3.0}}), scenario="cruise")
    agent = FirmwareAgent(env.cfg, elf=elf)
    run_episode(agent, env, "cruise", 4)
    agent.close()
    assert len(agent.boots) >= 2
    assert agent.boots[0].endswith(" reset=unknown(bootloader)"), agent.boots[0]
    assert agent.boots[1].endswith(" reset=watchdog"), agent.boots[1]
    seqs = [t.seq for t in agent.telemetry]
    assert seqs[seqs.index(0, 1) - 1] == 19  # hung at period 20, reset within the period budget


def test_watchdog_reset_without_a_bootloader_reads_the_marker(harness, tmp_path):
    elf = make_firmware(tmp_path / "hang", "EXTRA_DEFS=-DSF_TEST_HANG_AT_PERIOD=10")
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 2.0}}), scenario="cruise")
    agent = FirmwareAgent(env.cfg, elf=elf)
    run_episode(agent, env, "cruise", 4)
    agent.close()
    assert agent.boots[0].endswith(" reset=power-on") and agent.boots[1].endswith(" reset=watchdog"), agent.boots[:2]


@pytest.mark.parametrize("hidden,out_shifts,narrow", [
    (31, (0, 1), False), (31, (7, 8), False), (31, (9, 16), True), (31, (17, 30), True),
    (0, (0, 8), False), (0, (9, 16), False), (0, (17, 25), False), (0, (26, 30), True)])
def test_avr_requantisation_is_exact_for_every_shift(hidden, out_shifts, narrow, tmp_path):
    """Rows with every shift 0..30 in the int16 layer (32-bit, or 24-bit when ``narrow``) and
    the uint8 (24-bit) layers, ReLU and PWM outputs, first-layer biases beyond 24 bits: each
    byte-selection and multiply path of the assembly requantisation, bit for bit against the
    reference."""
    from sonarfollow.export.avrbench import shift_sweep_model
    from sonarfollow.export.cgen import acc24

    q = shift_sweep_model(8, out_shifts, hidden, narrow=narrow)
    if narrow or hidden:  # (a lone output layer's wide rows saturate for every input: constants)
        assert acc24(q) == narrow
    x = random_inputs(q, 300, seed=5)
    x[:2] = q.inputs.extreme_ints()
    r = run_elf(build_bench(q, x, tmp_path), len(x))
    assert r.selftest == 0
    np.testing.assert_array_equal(r.outputs, forward_int(q, x))
    if hidden:
        a = np.clip((x @ q.layers[0].w.astype(np.int64).T + q.layers[0].b) >> q.layers[0].shift, 0, 255)
        assert ((a > 0) & (a < 255)).any(axis=0).sum() > 20  # most rows inside their range sometimes


def test_profile_times_each_layer_of_a_three_layer_actor():
    """``avrbench --profile``'s per-layer run: three timings, outputs checked against the
    reference inside (it raises otherwise); two-layer actors are refused (figures only here)."""
    from sonarfollow.export.avrbench import profile_layers

    q = random_model(12, (8, 4))
    cyc = profile_layers(q, random_inputs(q, 4))
    assert cyc.shape == (3,) and np.all(cyc > 0)
    with pytest.raises(ValueError, match="three-layer"):
        profile_layers(random_model(8, (5,)), random_inputs(q, 1))
