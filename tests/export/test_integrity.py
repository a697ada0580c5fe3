"""Integrity of the model in flash: the exporter's CRC-32 equals the C code's over the same
bytes, and the boot self-test catches every single-byte corruption of the model data."""

import copy
import ctypes
import re
import subprocess

import numpy as np
import pytest

from sonarfollow.export.cgen import acc24, model_crc32, model_regions, render_header
from sonarfollow.export.ckernel import CKernel, build


def test_crc_in_the_header_is_the_c_codes_crc(qmodel):
    header = render_header(qmodel, "test", "0" * 64, "<mem>")
    crc = int(re.search(r"#define SF_POLICY_CRC32 0x([0-9A-F]{8})UL", header).group(1), 16)
    assert crc == model_crc32(qmodel)
    lib = CKernel(qmodel).lib
    lib.sf_policy_crc32.restype = ctypes.c_uint32
    assert lib.sf_policy_crc32() == crc
    n = int(re.search(r"#define SF_POLICY_MODEL_BYTES (\d+)u", header).group(1))
    sizes = qmodel.sizes
    rows = sum(sizes[1:])
    weights = sum(a * b for a, b in zip(sizes, sizes[1:]))
    golden = 2 * qmodel.golden_in.size + 2 * qmodel.golden_out.size
    # 4 bytes a ReLU row in 24 bits, 5 an output (PWM) row, 6 a row of a 32-bit first layer
    rec = 4 * (rows - sizes[-1]) + 5 * sizes[-1] + (0 if acc24(qmodel) else 2 * sizes[1])
    assert n == sum(len(d) for _, d in model_regions(qmodel)) == weights + rec + golden + 6 * len(qmodel.layers)


@pytest.mark.parametrize("which", ["weight", "golden"])
def test_crc_changes_with_any_model_value(qmodel, which):
    bad = copy.deepcopy(qmodel)
    if which == "weight":
        bad.layers[1].w = bad.layers[1].w.copy()
        bad.layers[1].w[0, 4] += 1 if bad.layers[1].w[0, 4] < 127 else -1
    else:
        bad.golden_out = bad.golden_out.copy()
        bad.golden_out[0, 0] += 1
    assert model_crc32(bad) != model_crc32(qmodel)


@pytest.mark.slow
def test_every_single_byte_corruption_is_caught(qmodel, tmp_path):
    """Each model byte (weights, records, golden vectors, layer dimensions) corrupted five ways
    in turn (bit 0, bit 7, all bits, bit 4, +1) under ASan/UBSan: the self-test refuses each, by
    its CRC, before any golden run could read out of bounds."""
    binary = build(qmodel, tmp_path, kind="cli", sanitize=True, writable_model=True)
    res = subprocess.run([str(binary), "sweep"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.fullmatch(r"bytes (\d+) corruptions (\d+) undetected (\d+) crc (\d+) golden (\d+)\n", res.stdout)
    assert m, res.stdout
    n_bytes, n_corr, undetected, by_crc, _ = map(int, m.groups())
    assert n_bytes == sum(len(d) for _, d in model_regions(qmodel))
    assert n_corr == 5 * n_bytes and undetected == 0 and by_crc == n_corr
    print(f"{n_bytes} model bytes x 5 corruptions: all {n_corr} caught by the CRC")


def test_golden_vectors_alone_would_miss_corruptions(qmodel):
    """Why the CRC: the golden vectors leave some +1 weight changes undetected."""
    from sonarfollow.export.quantize import forward_int

    missed = 0
    layer = qmodel.layers[1]
    for idx in range(0, layer.w.size, 7):
        bad = copy.deepcopy(qmodel)
        w = bad.layers[1].w = layer.w.copy()
        r, c = divmod(idx, w.shape[1])
        w[r, c] += 1 if w[r, c] < 127 else -1
        missed += np.array_equal(forward_int(bad, qmodel.golden_in), qmodel.golden_out)
    assert missed > 0


def test_the_exporter_refuses_bounds_the_avr_kernel_does_not_implement(qmodel):
    bad = copy.deepcopy(qmodel)
    bad.layers[0].hi = 127
    with pytest.raises(ValueError, match="layer 0: bounds"):
        render_header(bad, "test", "0" * 64, "<mem>")
