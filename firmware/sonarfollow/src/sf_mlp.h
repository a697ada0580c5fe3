/* Integer-only dense layers of the exported policy (see export/quantize.py for the arithmetic).
 * Weights, biases and shifts live in flash (SF_PROGMEM); activations in caller-owned SRAM.
 * Every pointer travels with its length; no float anywhere.
 *
 * y[o] = clamp(requant(b[o] + sum_i w[o][i] * x[i], shift[o]), lo, hi)
 *
 * Weights are stored offset-binary, wu = w + 128 (0..255): on the AVR an unsigned 8x8 MUL then
 * needs no sign extension, and sum_i w*x = sum_i wu*x - 128 * sum_i x, where sum_i x is
 * computed once per layer; int16 inputs into 32-bit accumulators are offset to unsigned too
 * (x + 32768, the exporter folds -32768 * sum_i wu into that layer's bias), in 24-bit ones
 * (sf_dense24_*) their signed high byte is multiplied signed (no fold). Rows are stored in groups of 4, then 2,
 * then 1, each group's weights interleaved input by input (export/cgen.py:kernel_weights).
 * Functions are named sf_dense_<input type>_<output type> (sf_dense24_*: int16 inputs in 24-bit
 * accumulators, for layers the exporter checked; uint8 inputs are 24-bit always); a row record's
 * bias is modulo 2^24 in 24-bit layers, whose every value w.x + b fits. Hidden activations are uint8
 * (ReLU). On the AVR the bounds are fixed, [0, 255] for uint8 and [-255, 255] for int16
 * outputs (the exporter emits no others); the host build honours lo/hi. */
#ifndef SF_MLP_H
#define SF_MLP_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Rows (output units) a layer may have: the exporter's width limit (agents/actor.py). */
#define SF_MLP_MAX_ROWS 32
/* Inputs a layer may have: the assembly's end test counts bytes of input in 8 bits. */
#define SF_MLP_MAX_COLS 127
/* Bytes per row record (bias, shift, multiplier): layers in 24-bit accumulators (uint8 inputs,
 * and sf_dense24_*) store the bias's low three bytes, the 32-bit int16 layer all four; a 24-bit
 * layer with uint8 (ReLU) outputs stores the bias's three bytes and one shift code instead. */
#define SF_MLP_REC24 5
#define SF_MLP_REC32 6
#define SF_MLP_REC24_RELU 4

typedef struct {
    const uint8_t *wu;    /* flash: n_out x n_in weights, w + 128, in row groups (see above) */
    const uint8_t *rec;   /* flash: n_out records of SF_MLP_REC24 or SF_MLP_REC32 bytes: the kernel
                           * bias (little-endian, 3 or 4 bytes), the shift s, and m = 2^(8 - r),
                           * r = s - 8 * ((s - 1) / 8) in 1..8 (0 when s == 0; s >= 24 in 24 bits:
                           * m of 24); SF_MLP_REC24_RELU bytes in a 24-bit layer with uint8
                           * outputs: the bias, then the shift code k (export/cgen.py:shift_code:
                           * 1 <= s <= 8: k = 2^(8 - s); 9 <= s <= 15: 0x80 | 2^(15 - s); else
                           * 0xE0 + s) */
    uint8_t n_in;
    uint8_t n_out;
    int16_t lo; /* saturation bounds; requires -256 <= lo and hi <= 255 (see sf_requant) */
    int16_t hi;
} sf_layer_t;

void sf_dense_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y);
/* int16 inputs in 24-bit accumulators (faster on the AVR): only for a layer whose every row's
 * w.x + b fits 24 bits over the inputs' whole range (the exporter checks and picks these). */
void sf_dense24_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y);
void sf_dense24_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y);
void sf_dense_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y);
void sf_dense_u8_u8(const sf_layer_t *l, const uint8_t *x, uint8_t *y);
void sf_dense_u8_i16(const sf_layer_t *l, const uint8_t *x, int16_t *y);

/* Three layers, l[0..2]: int16 inputs -> a (uint8, l[0].n_out) -> b (uint8, l[1].n_out) -> out
 * (int16): the same outputs as sf_dense24_i16_u8 (sf_mlp_forward3; sf_dense_i16_u8 for
 * sf_mlp_forward3_32), sf_dense_u8_u8, sf_dense_u8_i16 in turn. On the AVR one call: the
 * registers saved once, and each uint8 layer's input sum taken from the previous layer's stores. */
void sf_mlp_forward3(const sf_layer_t *l, const int16_t *in, uint8_t *a, uint8_t *b, int16_t *out);
void sf_mlp_forward3_32(const sf_layer_t *l, const int16_t *in, uint8_t *a, uint8_t *b, int16_t *out);

/* Arithmetic right shift (the bias carries the rounding), then saturation to [lo, hi]. */
int16_t sf_requant(int32_t acc, uint8_t shift, int16_t lo, int16_t hi);

#ifdef __cplusplus
}
#endif

#endif /* SF_MLP_H */
