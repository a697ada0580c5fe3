"""The C kernel, built on the host with warnings as errors and under sanitizers, against the
NumPy integer reference: bit for bit."""

import numpy as np
import pytest

from sonarfollow.export.ckernel import CKernel, build, run_cli
from sonarfollow.contract import PWM_MAX, InputState
from sonarfollow.export.export import action_error
from sonarfollow.export.quantize import forward_int


@pytest.fixture(scope="module")
def inputs(qmodel, calib):
    """10,000 random inputs (with out-of-range ticks and no echoes) and the rollout inputs."""
    spec = qmodel.inputs
    rnd = spec.ints_from_obs(spec.random_observations(10_000, seed=1))
    return np.concatenate([rnd, spec.ints_from_obs(calib)])


def test_inputs_cover_the_extremes(inputs, qmodel):
    spec = qmodel.inputs
    assert len(inputs) >= 10_000
    rng = [i for i, f in enumerate(spec.features) if f.kind == "RANGE"]
    prev = [i for i, f in enumerate(spec.features) if f.kind == "PREV_DUTY"]
    assert (inputs[:, rng] == spec.max_ticks).any()  # no echo
    assert (inputs[:, prev] == -PWM_MAX * spec.features[prev[0]].gain).any()


def test_c_kernel_is_bit_exact_with_the_reference(qmodel, inputs):
    ref = forward_int(qmodel, inputs)
    got = CKernel(qmodel).run(inputs)
    np.testing.assert_array_equal(got, ref)
    assert np.abs(ref).max() <= PWM_MAX
    assert len(np.unique(ref)) > 100  # the outputs are not all saturated


def test_sanitizer_build_is_bit_exact(qmodel, inputs, tmp_path):
    binary = build(qmodel, tmp_path, kind="cli", sanitize=True)
    np.testing.assert_array_equal(run_cli(binary, inputs), forward_int(qmodel, inputs))


def test_golden_self_test_catches_a_wrong_model(qmodel, tmp_path):
    import copy

    bad = copy.deepcopy(qmodel)
    bad.golden_out = bad.golden_out.copy()
    bad.golden_out[3, 1] += 1
    binary = build(bad, tmp_path, kind="cli")
    with pytest.raises(RuntimeError, match="exited 3"):
        run_cli(binary, np.zeros((1, qmodel.sizes[0])))


def test_int8_tracks_the_float_actor(actor, qmodel, calib):
    err = action_error(actor, qmodel, calib)
    print(f"float vs int8 duty error on rollouts: max {err['max']:.4f}, mean {err['mean']:.5f}")
    assert err["mean"] < 0.02 and err["max"] < 0.15


def test_range_inputs_are_exact(qmodel, calib):
    """Folding the normalisation into the first layer: the env's range observations map to the
    firmware's integers without rounding; a float policy's duty rounds to the nearest PWM step
    (an int8 policy's duties are PWM steps already)."""
    spec = qmodel.inputs
    ints = spec.ints_from_obs(calib)
    for j, f in enumerate(spec.features):
        tol = 0.5 / PWM_MAX + 1e-6 if f.kind == "PREV_DUTY" else 1e-6
        np.testing.assert_allclose(ints[:, j] * f.int_scale, calib[:, j], rtol=0, atol=tol, err_msg=f.name)


def test_input_state_is_what_the_firmware_builds(qmodel):
    """Readings out of range read as no echo (max_ticks); the first pair fills the history."""
    spec = qmodel.inputs
    st = InputState(spec)
    st.push((0, 7000))
    st.push((100, 5))
    st.push((5800, 1))
    x = st.firmware_inputs((-255, 3))[0]
    mt = spec.max_ticks
    assert x[: 6].tolist() == [mt, 1, 100, 5, mt, mt]
    gain = spec.features[spec.index("prev_duty_l")].gain
    assert x[6:8].tolist() == [-255 * gain, 3 * gain]


@pytest.mark.slow
@pytest.mark.parametrize("n_in,hidden", [(8, (17, 3)), (16, (5,)), (16, (32, 32)), (8, (1, 7))])
def test_sanitizer_build_is_bit_exact_for_every_row_group(n_in, hidden, tmp_path):
    """Rows in groups of 4, 2 and 1, one or two hidden layers, 8 or 16 int16 inputs: the host
    build of the same C under ASan/UBSan, 10,000 inputs over the firmware's whole input range."""
    from sonarfollow.export.avrbench import random_inputs, random_model

    q = random_model(n_in, hidden, seed=n_in + sum(hidden))
    x = random_inputs(q, 10_000, seed=3)
    x[0] = 0
    x[1:3] = q.inputs.extreme_ints()
    binary = build(q, tmp_path, kind="cli", sanitize=True)
    ref = forward_int(q, x)
    np.testing.assert_array_equal(run_cli(binary, x), ref)
    assert len(np.unique(ref)) > 50


@pytest.mark.parametrize("hidden,out_shifts,narrow", [(31, (0, 8), False), (31, (17, 30), True), (0, (3, 9), False),
                                                      (0, (26, 30), True)])
@pytest.mark.slow
def test_sanitizer_build_is_bit_exact_for_every_shift(hidden, out_shifts, narrow, tmp_path):
    """The hand-made models of every requantisation shift (the AVR's paths; 32- and 24-bit
    first layers) on the host build under ASan/UBSan, 10,000 inputs."""
    from sonarfollow.export.avrbench import random_inputs, shift_sweep_model

    q = shift_sweep_model(8, out_shifts, hidden, narrow=narrow)
    x = random_inputs(q, 10_000, seed=3)
    x[:2] = q.inputs.extreme_ints()
    binary = build(q, tmp_path, kind="cli", sanitize=True)
    np.testing.assert_array_equal(run_cli(binary, x), forward_int(q, x))


def test_a_row_saturated_for_every_input_is_stored_as_its_constant():
    """A row that saturates for every input (a dead ReLU unit, or one always at 255) is stored
    with weights 0, shift 0 and its constant as bias: the same outputs for every input in range,
    and inside the AVR's 24-bit accumulators; a live row is kept as it is."""
    from sonarfollow.export.cgen import constant_rows, reach
    from sonarfollow.export.quantize import QLayer

    w = np.array([[3, -2, 1], [3, -2, 1], [3, -2, 1], [100, 100, 100]], dtype=np.int8)
    l = QLayer(w, np.array([-(2**28), 2**28, 5, -4000], dtype=np.int32), np.array([4, 4, 4, 4], dtype=np.uint8), 0, 255)
    c = constant_rows(l, np.zeros(3), np.full(3, 255))
    assert c.w[:2].tolist() == [[0, 0, 0]] * 2 and c.b[:2].tolist() == [0, 255] and c.shift[:2].tolist() == [0, 0]
    np.testing.assert_array_equal(c.w[2:], w[2:])
    assert c.b[2:].tolist() == [5, -4000] and c.shift[2:].tolist() == [4, 4]
    x = np.array([[a, b, d] for a in range(0, 256, 15) for b in range(0, 256, 15) for d in (0, 1, 128, 255)])
    def out(q):
        return np.clip((x @ q.w.astype(np.int64).T + q.b) >> q.shift.astype(np.int64), 0, 255)

    np.testing.assert_array_equal(out(l), out(c))
    assert reach(c.w, c.b, np.zeros(3), np.full(3, 255)).max() < 2**23


def test_uint8_layer_rows_that_cannot_fit_24_bits_are_refused():
    from sonarfollow.export.cgen import kernel_bias

    with pytest.raises(ValueError, match="24-bit accumulator"):
        kernel_bias(np.array([[3, -2, 1]]), np.array([2**23]), False)


def test_first_layer_accumulators_are_24_bits_when_every_row_fits(qmodel, tmp_path):
    """The exporter picks the 24-bit int16 kernel only for a first layer whose every row stays
    within 24 bits over the whole input range (the shift-sweep model's wide rows do not)."""
    from sonarfollow.export.avrbench import shift_sweep_model
    from sonarfollow.export.cgen import acc24, render_header

    wide = shift_sweep_model(8, (0, 1))
    assert acc24(qmodel) and not acc24(wide)
    assert "sf_mlp_forward3(sf_layers," in render_header(qmodel, "t", "0", "m")  # three layers in one call
    assert "sf_mlp_forward3_32(sf_layers," in render_header(wide, "t", "0", "m")


def test_constant_rows_are_recorded_for_the_inline_requantisation():
    """A row without weights and with shift 0 (a constant row) is recorded as shift 1, bias 2b:
    the same output for every input (floor(2b / 2) = b), on the AVR's inline path; rows with
    weights, or with a shift already, keep theirs."""
    from sonarfollow.export.cgen import fast_constants, row_records

    w = np.array([[0, 0, 0], [0, 0, 0], [3, -2, 1], [0, 0, 0]], dtype=np.int8)
    b = np.array([255, -7, 40, 12])
    s = np.array([0, 0, 0, 3])
    s2, b2 = fast_constants(w, b, s)
    assert s2.tolist() == [1, 1, 0, 3] and b2.tolist() == [510, -14, 40, 12]
    x = np.array([[a, c, d] for a in (0, 17, 255) for c in (0, 99, 255) for d in (0, 1, 254)])
    def out(bias, shift):
        return np.clip((x @ w.astype(np.int64).T + bias) >> shift, 0, 255)

    np.testing.assert_array_equal(out(b, s), out(b2, s2))
    rec = row_records(w, b, s, int16_inputs=False).reshape(4, 5)
    assert rec[:, 3].tolist() == [1, 1, 0, 3]  # the shift byte
    assert rec[0, :3].tolist() == [510 & 255, 510 >> 8, 0]


def test_shift_codes_cover_every_shift_and_refuse_other_bytes():
    """A 24-bit ReLU row's one-byte shift code: every shift 0..31 round-trips, 1..15 are the
    multipliers the AVR uses directly, and a byte that is no code is refused with its row."""
    from sonarfollow.export.cgen import multiplier, shift_code, shift_from_code

    s = np.arange(32)
    k = shift_code(s)
    assert len(set(k.tolist())) == 32 and np.array_equal(shift_from_code(k), s)
    lo, hi = (s >= 1) & (s <= 8), (s >= 9) & (s <= 15)
    assert np.array_equal(k[lo], multiplier(s[lo], 24))  # k itself multiplies (b:a)
    assert np.array_equal((2 * k[hi]) % 256, multiplier(s[hi], 24)) and np.all(k[hi] > 0x80)  # 2k (c:b)
    assert np.all(k[~(lo | hi)] >= 0xE0)
    for bad in (0x00, 0x03, 0x83, 0xC1, 0xDF):
        with pytest.raises(ValueError, match=f"row 1: 0x{bad:02X} is not a shift code"):
            shift_from_code([0x80, bad])
    with pytest.raises(ValueError, match="outside 0..31"):
        shift_code([32])


@pytest.mark.parametrize("n_out, n_in, int16_inputs, acc_bits, relu", [
    (16, 12, True, 24, False), (16, 12, True, 24, True), (7, 12, True, 32, True), (5, 16, False, 24, False),
    (5, 16, False, 24, True)])
def test_the_flash_layout_reads_back_through_cgens_inverses(n_out, n_in, int16_inputs, acc_bits, relu):
    """What the telemetry replays is decoded by cgen itself: layout and records round-trip (4
    bytes a row in a 24-bit ReLU layer, 5 in a 24-bit output layer, 6 in a 32-bit one)."""
    from sonarfollow.export import cgen

    rng = np.random.default_rng(n_out)
    w = rng.integers(-128, 128, (n_out, n_in))
    b = rng.integers(-2**12, 2**12, n_out) if acc_bits == 24 else rng.integers(-2**28, 2**28, n_out)
    s = rng.integers(0, 32, n_out)
    assert np.array_equal(cgen.weights_from_kernel(cgen.kernel_weights(w), n_out, n_in), w)
    rec = cgen.row_records(w, b, s, int16_inputs=int16_inputs, acc_bits=acc_bits, relu=relu)
    assert len(rec) == n_out * (6 if acc_bits == 32 else 4 if relu else 5)
    b2, s2 = cgen.rows_from_records(rec, w, int16_inputs=int16_inputs)
    assert np.array_equal(b2, b) and np.array_equal(s2, s)
    with pytest.raises(ValueError, match="record bytes"):
        cgen.rows_from_records(rec[:-1], w, int16_inputs=int16_inputs)
    with pytest.raises(ValueError, match="weight bytes"):
        cgen.weights_from_kernel(cgen.kernel_weights(w)[1:], n_out, n_in)
