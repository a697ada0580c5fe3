"""The quantised policy as a C header of PROGMEM arrays (``sf_policy_data.h``): emitted
(:func:`render_header`) and read back into the integer model (:func:`load_header_model`)."""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import numpy as np

from sonarfollow.contract import PWM_MAX, Feature, ObservationSpec
from sonarfollow.export.quantize import ACT_MAX, QLayer, QuantModel, forward_int

HEADER_NAME = "sf_policy_data.h"


def _array(ctype: str, name: str, values: np.ndarray, per_line: int = 16) -> str:
    flat = [int(v) for v in np.asarray(values).reshape(-1)]
    dims = f"[{len(flat)}]"  # flat, row-major: rows of a weight matrix are its output units
    body = []
    for i in range(0, len(flat), per_line):
        body.append("    " + ", ".join(str(v) for v in flat[i:i + per_line]) + ",")
    return f"static SF_MODEL_CONST {ctype} {name}{dims} SF_PROGMEM = {{\n" + "\n".join(body) + "\n};\n"


def model_bytes(q: QuantModel) -> int:
    """Bytes of model data the firmware keeps in flash (what the CRC covers)."""
    return sum(len(d) for _, d in model_regions(q))


def model_regions(q: QuantModel) -> list[tuple[str, bytes]]:
    """Every model byte in flash, in the order the firmware's CRC-32 reads them: per layer the
    weights and the row records, then the golden inputs and outputs (int16 little-endian), then
    the layer table's dimensions (n_in, n_out, lo, hi as int16 little-endian, per layer)."""
    regions = []
    layers = kernel_layers(q)
    for i, (l, rec) in enumerate(zip(layers, layer_records(q, layers))):
        regions.append((f"sf_w{i}", kernel_weights(l.w).astype(np.uint8).tobytes()))
        regions.append((f"sf_r{i}", rec.tobytes()))
    regions.append(("sf_golden_in", np.asarray(q.golden_in, dtype="<i2").tobytes()))
    regions.append(("sf_golden_out", np.asarray(q.golden_out, dtype="<i2").tobytes()))
    dims = b"".join(np.array([l.w.shape[1], l.w.shape[0]], dtype=np.uint8).tobytes()
                    + np.array([l.lo, l.hi], dtype="<i2").tobytes() for l in q.layers)
    regions.append(("sf_layers (dimensions)", dims))
    return regions


def model_crc32(q: QuantModel) -> int:
    """CRC-32 (IEEE 802.3, zlib's) over :func:`model_regions`: what the firmware checks at boot."""
    crc = 0
    for _, data in model_regions(q):
        crc = zlib.crc32(data, crc)
    return crc


def group_sizes(n_out: int) -> list[int]:
    """Rows per group as the kernel computes them: fours, then a two, then a one."""
    return [4] * (n_out // 4) + [2] * (n_out % 4 // 2) + [1] * (n_out % 2)


def kernel_weights(w: np.ndarray) -> np.ndarray:
    """The flash layout of a weight matrix (out, in): offset binary (w + 128), rows in groups
    (``group_sizes``), each group's weights interleaved input by input, so that the kernel reads
    the g weights of one input in a row."""
    wu = np.asarray(w, dtype=np.int64) + 128
    parts, r = [], 0
    for g in group_sizes(wu.shape[0]):
        parts.append(wu[r:r + g].T.reshape(-1))  # (in, g) row-major
        r += g
    return np.concatenate(parts)


def weights_from_kernel(wu: np.ndarray, n_out: int, n_in: int) -> np.ndarray:
    """The weight matrix (out, in) back from its flash layout: the inverse of :func:`kernel_weights`."""
    wu = np.asarray(wu, dtype=np.int64).reshape(-1)
    if len(wu) != n_out * n_in:
        raise ValueError(f"{len(wu)} weight bytes for a layer of {n_out} x {n_in}")
    w, r, k = np.zeros((n_out, n_in), np.int64), 0, 0
    for g in group_sizes(n_out):
        w[r:r + g] = wu[k:k + n_in * g].reshape(n_in, g).T - 128
        r, k = r + g, k + n_in * g
    return w


ACC24_MAX = 2**23 - 1
"""uint8-input layers accumulate in 24 bits on the AVR (and an int16-input layer does when it
can): every value w·x + b a row can take must fit."""


def _row_extremes(w: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the least and the largest w·x over x in [x_lo, x_hi]."""
    w = np.asarray(w, dtype=np.int64)
    x_lo, x_hi = np.asarray(x_lo, dtype=np.int64), np.asarray(x_hi, dtype=np.int64)
    return np.where(w > 0, w * x_lo, w * x_hi).sum(axis=1), np.where(w > 0, w * x_hi, w * x_lo).sum(axis=1)


def reach(w: np.ndarray, b: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray) -> np.ndarray:
    """Per row, the largest |w·x + b| over x in [x_lo, x_hi]."""
    lo, hi = _row_extremes(w, x_lo, x_hi)
    b = np.asarray(b, dtype=np.int64)
    return np.maximum(np.abs(b + lo), np.abs(b + hi))


def constant_rows(l: QLayer, x_lo: np.ndarray, x_hi: np.ndarray) -> QLayer:
    """The layer with every row that saturates for all inputs in [x_lo, x_hi] (w·x + b always
    at or beyond ``hi · 2^s``, or always at or below ``(lo + 1) · 2^s − 1``: a dead ReLU unit,
    say) written as the constant it is: weights 0, shift 0, bias ``hi`` or ``lo``. The same
    output for every such input, and a row the AVR's 24-bit accumulators hold."""
    v_lo, v_hi = _row_extremes(l.w, x_lo, x_hi)
    b = l.b.astype(np.int64)
    s = l.shift.astype(np.int64)
    high = b + v_lo >= l.hi * 2**s
    low = b + v_hi <= (l.lo + 1) * 2**s - 1
    const = high | low
    w = np.where(const[:, None], 0, l.w).astype(np.int8)
    return QLayer(w, np.where(high, l.hi, np.where(low, l.lo, b)).astype(np.int32),
                  np.where(const, 0, s).astype(np.uint8), l.lo, l.hi)


def input_range(q: QuantModel) -> tuple[np.ndarray, np.ndarray]:
    """The first layer's inputs: every feature's least and largest firmware integer."""
    lo, hi = q.inputs.extreme_ints()
    return lo, hi


def kernel_layers(q: QuantModel) -> list[QLayer]:
    """The layers as the firmware holds them: :func:`constant_rows` over each layer's input
    range (the contract's for the first, [0, 255] after a ReLU). Outputs equal
    :func:`~sonarfollow.export.quantize.forward_int`'s for every input the firmware builds."""
    out = []
    for i, l in enumerate(q.layers):
        n = l.w.shape[1]
        out.append(constant_rows(l, *(input_range(q) if i == 0 else (np.zeros(n), np.full(n, ACT_MAX)))))
    return out


def acc24(q: QuantModel) -> bool:
    """Whether the first (int16-input) layer runs in 24-bit accumulators on the AVR: every row's
    w·x + b (of :func:`kernel_layers`) fits 24 bits over the whole input range — then its sums
    are exact modulo 2^24, and so is the result."""
    l = kernel_layers(q)[0]
    return bool(reach(l.w, l.b, *input_range(q)).max(initial=0) <= ACC24_MAX)


def kernel_bias(w: np.ndarray, b: np.ndarray, int16_inputs: bool, offset_inputs: bool | None = None) -> np.ndarray:
    """The bias as stored: for int16 inputs in 32-bit accumulators (``offset_inputs``, the
    default for int16 inputs) the kernel offsets each input by +32768 (to multiply unsigned), so
    -32768 · sum_i (w + 128) is folded in here; the 24-bit int16 layer multiplies the signed high
    byte (MULSU) and needs no fold (pass ``offset_inputs=False``). Refuses a layer whose kernel
    sums could leave int32 at any step: the dot product of offset inputs (< n · 65536 · 255),
    the input-sum correction (128 · sum x) and the folded bias; and a uint8-input layer with a
    row whose w·x + b can leave the AVR kernel's 24-bit accumulators."""
    w = np.asarray(w, dtype=np.int64)
    kb = np.asarray(b, dtype=np.int64).copy()
    n = w.shape[1]
    if int16_inputs:
        if int16_inputs if offset_inputs is None else offset_inputs:
            kb -= 32768 * (w + 128).sum(axis=1)
        x_max, dot_max = 32768, n * 65535 * 255
    else:
        r = reach(w, kb, np.zeros(n), np.full(n, 255))
        if np.any(r > ACC24_MAX):
            k = int(np.argmax(r))
            raise ValueError(f"row {k} of a layer of {n} uint8 inputs: its values (up to {int(r[k])}) do not "
                             f"fit the AVR kernel's 24-bit accumulator")
        x_max, dot_max = 255, n * 255 * 255
    worst = np.abs(kb) + 128 * n * x_max + dot_max
    if np.any(worst > 2**31 - 1):
        raise ValueError(f"a layer of {n} inputs: the kernel's int32 sums could overflow (bound {int(worst.max())})")
    return kb


REC_BYTES = {24: 5, 32: 6}
"""Bytes per row record, by the layer's accumulator width: the kernel bias (little-endian; in
24-bit layers its low three bytes, as the sums are exact modulo 2^24), the shift s, the
multiplier m (:func:`multiplier`). A ReLU layer of 24 bits stores :data:`REC_RELU24` bytes."""

REC_RELU24 = 4
"""Bytes per row record of a ReLU (uint8-output) layer in 24-bit accumulators: the bias's low
three bytes and one shift code (:func:`shift_code`), which the AVR's inline requantisation
uses as its multiplier."""

SLOW_CODE = 0xE0
"""Shift codes from here on are s + 0xE0 (:func:`shift_code`)."""


def shift_code(shift: np.ndarray) -> np.ndarray:
    """The one-byte shift code of a 24-bit ReLU row: for 1 <= s <= 8 the multiplier itself,
    k = 2^(8 − s) (0x01..0x80: the AVR keeps hi((v mod 2^16) · k)); for 9 <= s <= 15,
    k = 0x80 | 2^(15 − s) (0x81..0xC0: the multiplier 2^(16 − s) is 2k mod 256, on v's upper
    16 bits); any other shift (0, 16..31: the kernel's slow path) k = 0xE0 + s."""
    s = np.asarray(shift, dtype=np.int64)
    if np.any((s < 0) | (s > 31)):
        raise ValueError("a requantisation shift is outside 0..31")
    lo, hi = (s >= 1) & (s <= 8), (s >= 9) & (s <= 15)
    return np.where(lo, 1 << np.clip(8 - s, 0, 7), np.where(hi, 0x80 | (1 << np.clip(15 - s, 0, 6)), SLOW_CODE + s))


def shift_from_code(code: np.ndarray) -> np.ndarray:
    """The shifts back from :func:`shift_code`'s bytes (any 0xE0 + s: the slow path computes
    every shift); refuses a byte that is no shift code, naming its row."""
    k = np.asarray(code, dtype=np.int64).reshape(-1)
    pow2 = (k > 0) & (k & (k - 1) == 0)
    low = k & 0x7F
    lo = pow2 & (k <= 0x80)
    hi = (k > 0x80) & (low <= 0x40) & (low & (low - 1) == 0)
    bad = ~(lo | hi | (k >= SLOW_CODE))
    if bad.any():
        r = int(np.argmax(bad))
        raise ValueError(f"row {r}: 0x{int(k[r]):02X} is not a shift code")
    log2 = lambda v: np.log2(np.maximum(v, 1)).round().astype(np.int64)  # noqa: E731 (exact powers of two)
    return np.where(lo, 8 - log2(k), np.where(hi, 15 - log2(low), k - SLOW_CODE))


def multiplier(shift: np.ndarray, acc_bits: int) -> np.ndarray:
    """The requantisation multiplier of each row's record: the AVR kernel computes floor(v / 2^s)
    as a byte selection by s (0 | 1..8 | 9..16 | 17..) and a multiply by m = 2^(8 − r),
    r = s − 8·((s − 1) // 8) in 1..8, keeping the high byte; m = 0 for s = 0 (unused). A 24-bit
    accumulator has floor(v / 2^s) = floor(v / 2^24) for s >= 24: m of s = 24."""
    s = np.asarray(shift, dtype=np.int64)
    s = np.minimum(s, 24) if acc_bits == 24 else s
    return np.where(s > 0, 1 << (7 - ((np.maximum(s, 1) - 1) & 7)), 0)


def fast_constants(w: np.ndarray, b: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows without weights (:func:`constant_rows`) and shift 0 as shift 1 and bias 2b: the same
    output, floor(2b / 2) = b, on the AVR kernel's inline requantisation path (shift 0 takes
    its slow path)."""
    s = np.asarray(shift, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    const = ~np.asarray(w).any(axis=1) & (s == 0)
    return np.where(const, 1, s), np.where(const, 2 * b, b)


def row_records(w: np.ndarray, b: np.ndarray, shift: np.ndarray, int16_inputs: bool,
                acc_bits: int | None = None, relu: bool = False) -> np.ndarray:
    """The flash records of a layer's rows (``REC_BYTES[acc_bits]`` each, :data:`REC_RELU24`
    for a ``relu`` layer of 24 bits), as bytes; the accumulators are 24 bits for uint8 inputs,
    32 for int16 inputs unless ``acc_bits`` says 24 (:func:`acc24`)."""
    acc_bits = acc_bits or (32 if int16_inputs else 24)
    if acc_bits not in REC_BYTES or (acc_bits == 32 and not int16_inputs):
        raise ValueError(f"accumulators of {acc_bits} bits: the kernel has 24 (any layer) and 32 (int16 inputs)")
    s = np.asarray(shift, dtype=np.int64)
    if np.any((s < 0) | (s > 31)):
        raise ValueError("a requantisation shift is outside 0..31")
    s, b = fast_constants(w, b, s)
    kb = kernel_bias(w, b, int16_inputs, offset_inputs=int16_inputs and acc_bits == 32)
    kb = kb.astype("<i4").view(np.uint8).reshape(-1, 4)
    if relu and acc_bits == 24:
        rec = np.zeros((len(kb), REC_RELU24), dtype=np.uint8)
        rec[:, :3] = kb[:, :3]
        rec[:, 3] = shift_code(s)
        return rec.reshape(-1)
    n = REC_BYTES[acc_bits]
    rec = np.zeros((len(kb), n), dtype=np.uint8)
    rec[:, :n - 2] = kb[:, :n - 2]
    rec[:, n - 2] = s
    rec[:, n - 1] = multiplier(s, acc_bits)
    return rec.reshape(-1)


def rows_from_records(rec: np.ndarray, w: np.ndarray, int16_inputs: bool) -> tuple[np.ndarray, np.ndarray]:
    """(bias, shift) of a layer's rows back from its flash records: the inverse of
    :func:`row_records` (the record size says the accumulator width, and 4 bytes a 24-bit ReLU
    layer's shift code). A constant row comes back as :func:`fast_constants` stored it (shift 1,
    bias 2b: the same outputs)."""
    w = np.asarray(w, dtype=np.int64)
    n_out = w.shape[0]
    rec = np.asarray(rec, dtype=np.uint8).reshape(-1)
    n = len(rec) // max(n_out, 1)
    sizes = (REC_RELU24, *REC_BYTES.values())
    if n not in sizes or len(rec) != n * n_out:
        raise ValueError(f"{len(rec)} record bytes, not {' or '.join(map(str, sizes))} per row of {n_out}")
    rec = rec.reshape(n_out, n)
    bias_bytes = 3 if n == REC_RELU24 else n - 2
    kb = np.zeros((n_out, 4), np.uint8)
    kb[:, :bias_bytes] = rec[:, :bias_bytes]
    b = kb.view("<i4").reshape(-1).astype(np.int64)
    if int16_inputs and n == REC_BYTES[32]:  # the +32768 input offset :func:`kernel_bias` folded in
        b = b + 32768 * (w + 128).sum(axis=1)
    if bias_bytes == 3:  # the bias fits 24 bits (the exporter checked): sign-extend its low 3 bytes
        b = ((b & 0xFFFFFF) ^ 0x800000) - 0x800000
    if n == REC_RELU24:
        return b, shift_from_code(rec[:, 3])
    return b, rec[:, n - 2].astype(np.int64)


def layer_records(q: QuantModel, layers: list[QLayer] | None = None) -> list[np.ndarray]:
    """Every layer's row records as the firmware holds them (of :func:`kernel_layers`)."""
    layers = kernel_layers(q) if layers is None else layers
    first = 24 if acc24(q) else 32
    return [row_records(l.w, l.b, l.shift, int16_inputs=i == 0, acc_bits=first if i == 0 else 24,
                        relu=i < len(layers) - 1) for i, l in enumerate(layers)]


def render_header(q: QuantModel, tool: str, model_sha256: str, model_path: str) -> str:
    sizes = q.sizes
    n_layers = len(q.layers)
    hidden = sizes[1:-1]
    out = [
        f"/* GENERATED by {tool} -- do not edit; re-run the export instead.",
        f" * source model: {model_path}",
        f" * model sha256: {model_sha256}",
        f" * actor digest: {q.source_digest}",
        f" * layers: {' -> '.join(str(s) for s in sizes)} (ReLU), int8 weights (stored +128, rows in groups",
        " * of 4/2/1 interleaved by input), per row a record: the bias (first layer:",
        " * -32768 * sum(w + 128) folded in if 32-bit; 3 bytes in 24-bit layers, 4 in a 32-bit one),",
        " * then shift and multiplier (a 24-bit ReLU layer: one shift code); a row saturated for every input",
        " * stored as that constant (weights 0; its record shift 1, bias 2b);",
        " * uint8 activations,",
        " * rounding-shift requantisation; inputs int16 (the contract's features), output PWM.",
        f" * flash (model data): {model_bytes(q)} B; SRAM (inference buffers): {q.sram_bytes()} B */",
        "#ifndef SF_POLICY_DATA_H",
        "#define SF_POLICY_DATA_H",
        "",
        "/* Dimensions for any includer; the arrays and the forward pass only where",
        " * SF_POLICY_DATA_IMPL is defined (sf_policy.c), after sf_mlp.h and sf_pgm.h. */",
        "",
        f'#define SF_POLICY_SHA256 "{model_sha256[:16]}"',
        f"#define SF_POLICY_N_IN {sizes[0]}",
        f"#define SF_POLICY_N_OUT {sizes[-1]}",
        f"#define SF_POLICY_N_LAYERS {n_layers}",
        f"#define SF_POLICY_MAX_TICKS {q.inputs.max_ticks}",
        f"#define SF_POLICY_MAX_HIDDEN {max(hidden) if hidden else 1}",
        f"#define SF_POLICY_N_GOLDEN {len(q.golden_in)}",
        f"#define SF_POLICY_CRC32 0x{model_crc32(q):08X}UL /* over every model byte, see sf_policy.c */",
        f"#define SF_POLICY_MODEL_BYTES {model_bytes(q)}u",
        f"#define SF_POLICY_ACC24 {int(acc24(q))} /* the first layer in 24-bit accumulators on the AVR */",
        "",
        "/* the observation the policy was trained on (sonarfollow/contract/features.py): sf_inputs.c builds it */",
        *render_features(q.inputs),
        "",
        "/* Bounds of the integer inputs the firmware builds (int16, and int on the AVR is 16 bits):",
        " * every feature's raw_max * gain is a 16-bit product (computed in long: on the AVR the check",
        " * itself would wrap). */",
        f"#define SF_POLICY_PWM_MAX {PWM_MAX}",
        "_Static_assert(SF_POLICY_MAX_TICKS <= 32767L, \"ticks do not fit the int16 input\");",
        "#define SF_OBS_BOUND(kind, side, lag, raw_max, gain) \\",
        "    _Static_assert((long)(raw_max) * (long)(gain) <= 32767L, \"an input of \" #kind \" overflows int16\");",
        "SF_OBS_FEATURES(SF_OBS_BOUND)",
        "#undef SF_OBS_BOUND",
        "",
    ]
    out.append("#ifdef SF_POLICY_DATA_IMPL\n")
    layers = kernel_layers(q)
    for i, (l, rec) in enumerate(zip(layers, layer_records(q, layers))):
        out.append(_array("uint8_t", f"sf_w{i}", kernel_weights(l.w)))
        out.append(_array("uint8_t", f"sf_r{i}", rec, per_line=2 * (len(rec) // len(l.b))))
    for i, l in enumerate(q.layers):
        want = (-PWM_MAX, PWM_MAX) if i == n_layers - 1 else (0, ACT_MAX)
        if (l.lo, l.hi) != want:
            raise ValueError(f"layer {i}: bounds [{l.lo}, {l.hi}]; the AVR kernel requantises to {list(want)} only")
    out.append("static SF_MODEL_CONST sf_layer_t sf_layers[SF_POLICY_N_LAYERS] = {")
    for i, l in enumerate(q.layers):
        out.append(f"    {{sf_w{i}, sf_r{i}, {l.w.shape[1]}, {l.w.shape[0]}, {l.lo}, {l.hi}}},")
    out.append("};\n")
    out.append(_array("int16_t", "sf_golden_in", q.golden_in))
    out.append(_array("int16_t", "sf_golden_out", q.golden_out))
    names = [name for name, _ in model_regions(q)[:-1]]
    out.append("/* the flash arrays in CRC order (an X-macro), and the layer table's pointers to them */")
    out.append("#define SF_POLICY_REGIONS(X) " + " ".join(f"X({n})" for n in names))
    out.append("#define SF_POLICY_LAYERS_POINT_RIGHT() (" + " && ".join(
        f"sf_layers[{i}].wu == sf_w{i} && sf_layers[{i}].rec == sf_r{i}" for i in range(n_layers)) + ")\n")
    # the forward pass: int16 in -> uint8 hidden (ping-pong buffers) -> int16 out
    first = "sf_dense24_i16" if acc24(q) else "sf_dense_i16"  # 24- or 32-bit accumulators on the AVR
    body = ["/* one out-of-line copy: sf_policy_run and the self-test share it */",
            "static __attribute__((noinline, unused)) void sf_policy_forward(const int16_t *in, int16_t *out)", "{"]
    if n_layers == 1:
        body.append(f"    {first}_i16(&sf_layers[0], in, out);")
    else:
        body.append("    static uint8_t a[SF_POLICY_MAX_HIDDEN]; /* static: no stack frame to set up (the same RAM) */")
        if n_layers == 3:
            body.append("    static uint8_t b[SF_POLICY_MAX_HIDDEN];")
        if n_layers == 3:
            body.append(f"    sf_mlp_forward3{'' if acc24(q) else '_32'}(sf_layers, in, a, b, out);")
        else:
            body.append(f"    {first}_u8(&sf_layers[0], in, a);")
            body.append("    sf_dense_u8_i16(&sf_layers[1], a, out);")
    body.append("}")
    out.append("\n".join(body))
    out.append("\n#endif /* SF_POLICY_DATA_IMPL */")
    out.append("\n#endif /* SF_POLICY_DATA_H */\n")
    return "\n".join(out)


# -- the header, read back -------------------------------------------------------------------------
class HeaderError(ValueError):
    """An exported header that cannot be read back as the model it says it holds."""


def _c_array(text: str, name: str) -> np.ndarray:
    m = re.search(rf"\b{name}\[[^\]]*\](?:\[[^\]]*\])? SF_PROGMEM = \{{(.*?)\}};", text, re.S)
    if not m:
        raise HeaderError(f"no array {name}")
    return np.array([int(v) for v in re.findall(r"-?\d+", m.group(1))], dtype=np.int64)


def _c_define(text: str, name: str) -> str:
    m = re.search(rf"#define {name} (.+?)(?:\s*/\*.*)?$", text, re.M)
    if not m:
        raise HeaderError(f"no #define {name}")
    return m.group(1).strip()


def load_header_model(header: str | Path) -> QuantModel:
    """The QuantModel the firmware holds, read back from an exported ``sf_policy_data.h`` (the
    file, or its folder): weights and row records undone from the kernel's flash layout
    (:func:`weights_from_kernel`, :func:`rows_from_records`), the observation from its
    ``SF_OBS_FEATURES``. Checked: the header's own CRC-32, observation signature and golden
    vectors must come out of what was read; else a :class:`HeaderError` naming the file."""
    path = Path(header)
    if path.is_dir():
        path = path / HEADER_NAME
    if not path.is_file():
        raise HeaderError(f"no exported policy header at {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise HeaderError(f"{path}: not an exported header: not UTF-8 text (byte {exc.start})") from None
    try:  # a number that is none, an array of the wrong length: all ValueErrors, named with the file
        q, crc = _parse_header(text)
    except ValueError as exc:
        raise HeaderError(f"{path}: {exc}") from None
    if model_crc32(q) != crc:
        raise HeaderError(f"{path}: the model read back has CRC-32 {model_crc32(q):08x}, the header says {crc:08x}")
    if not np.array_equal(forward_int(q, q.golden_in), q.golden_out):
        raise HeaderError(f"{path}: the model read back misses its own golden vectors")
    return q


def _parse_header(text: str) -> tuple[QuantModel, int]:
    """The header's model and the CRC-32 it states."""
    max_ticks = int(_c_define(text, "SF_POLICY_MAX_TICKS"))
    feats = []
    for kind, side, lag, raw_max, gain, name in re.findall(
            r"X\(SF_FEAT_(\w+), (\d+), (\d+), (\d+), (\d+)\) /\* (\w+) \*/", text):
        feats.append(Feature(name, kind, int(side), int(lag), "", int(raw_max), int(gain), 0.0, 1.0, ""))
    spec = ObservationSpec(tuple(feats), int(_c_define(text, "SF_OBS_HISTORY")), max_ticks,
                           int(_c_define(text, "SF_OBS_MEMORY_PERIODS")))
    if f'"{spec.signature()}"' != _c_define(text, "SF_OBS_SIGNATURE"):
        raise HeaderError("the observation read back does not match its SF_OBS_SIGNATURE")
    table = re.findall(r"\{sf_w(\d+), sf_r\d+, (\d+), (\d+), (-?\d+), (-?\d+)\}", text)
    if not table:
        raise HeaderError("no layer table (sf_layers)")
    layers = []
    for i, n_in, n_out, lo, hi in table:
        try:  # the flash layout undone by the inverses above
            w = weights_from_kernel(_c_array(text, f"sf_w{i}"), int(n_out), int(n_in))
            b, shift = rows_from_records(_c_array(text, f"sf_r{i}").astype(np.uint8), w, int16_inputs=i == "0")
        except ValueError as e:
            raise HeaderError(f"layer {i}: {e}") from None
        layers.append(QLayer(w.astype(np.int8), b.astype(np.int32), shift.astype(np.uint8), int(lo), int(hi)))
    n_golden = int(_c_define(text, "SF_POLICY_N_GOLDEN"))
    q = QuantModel(layers, spec, [], _c_define(text, "SF_POLICY_SHA256").strip('"'),
                   _c_array(text, "sf_golden_in").reshape(n_golden, -1),
                   _c_array(text, "sf_golden_out").reshape(n_golden, -1))
    return q, int(_c_define(text, "SF_POLICY_CRC32").rstrip("UL"), 16)


def render_features(spec: ObservationSpec) -> list[str]:
    """The observation as C defines and an X-macro (emitted into each policy header, so a
    firmware build always builds the inputs its policy was trained on)."""
    lines = [f"#define SF_OBS_N {spec.n}", f"#define SF_OBS_HISTORY {spec.history}",
             f"#define SF_OBS_MEMORY_PERIODS {spec.memory_periods}",
             f'#define SF_OBS_SIGNATURE "{spec.signature()}"',
             "/* X(kind, side, lag, raw_max, gain): the inputs in order, see sonarfollow/contract/features.py */",
             "#define SF_OBS_FEATURES(X) \\"]
    for f in spec.features:
        lines.append(f"    X(SF_FEAT_{f.kind}, {f.side}, {f.lag}, {f.raw_max}, {f.gain}) /* {f.name} */ \\")
    lines.append("    /* end */")
    return lines
