"""The exported header read back into the integer model (``cgen.load_header_model``): what the
pipeline's int8 stage evaluates and the telemetry replay checks the robot against."""

import numpy as np
import pytest

from sonarfollow.export.cgen import HEADER_NAME, HeaderError, load_header_model, model_crc32, render_header
from sonarfollow.export.quantize import forward_int


@pytest.fixture
def header(qmodel, tmp_path):
    path = tmp_path / HEADER_NAME
    path.write_text(render_header(qmodel, "test", "0" * 64, "model.zip"))
    return path


def _edit_first(text: str, array: str, new) -> str:
    """``text`` with the first value of ``array`` replaced by ``new(old)``."""
    j = text.index("{", text.index(f"{array}[")) + 1
    k = text.index(",", j)
    return text[:j] + f" {new(int(text[j:k]))}" + text[k:]


@pytest.mark.slow
def test_the_header_read_back_is_the_exported_model(qmodel, header):
    for where in (header, header.parent):  # the file or its folder
        back = load_header_model(where)
        x = qmodel.inputs.random_ints(500, seed=1)
        assert model_crc32(back) == model_crc32(qmodel)
        np.testing.assert_array_equal(forward_int(back, x), forward_int(qmodel, x))
        assert back.inputs.signature() == qmodel.inputs.signature()


def test_a_header_that_is_not_what_it_says_is_refused(header):
    text = header.read_text()
    header.write_text(_edit_first(text, "sf_w0", lambda v: (v + 1) % 256))
    with pytest.raises(HeaderError, match=f"{header}: the model read back has CRC-32"):
        load_header_model(header)


def test_a_damaged_header_is_refused_naming_the_file_and_what_is_wrong(header, tmp_path):
    text = header.read_text()
    cases = {
        "no exported policy header": None,  # no file at all
        "layer 0: .* record bytes": _drop_last_value(text, "sf_r0"),
        "no #define SF_POLICY_N_GOLDEN": text.replace("#define SF_POLICY_N_GOLDEN", "#define SF_N_GOLDEN"),
        "invalid literal": text.replace("#define SF_POLICY_MAX_TICKS ", "#define SF_POLICY_MAX_TICKS x"),
        "does not match its SF_OBS_SIGNATURE": text.replace('#define SF_OBS_SIGNATURE "', '#define SF_OBS_SIGNATURE "0'),
    }
    for k, (match, content) in enumerate(cases.items()):
        path = tmp_path / f"case{k}" / HEADER_NAME
        if content is not None:
            path.parent.mkdir()
            path.write_text(content)
        with pytest.raises(HeaderError, match=match) as err:
            load_header_model(path)
        assert str(path) in str(err.value)


def _drop_last_value(text: str, array: str) -> str:
    """``text`` with the last value of ``array`` removed (an array one byte short)."""
    end = text.index("};", text.index(f"{array}["))
    last = text.rindex(",", 0, text.rindex(",", 0, end))  # the comma before the last value
    return text[:last + 1] + text[text.rindex(",", 0, end) + 1:]
