/* Integer-only dense layers of the exported policy (see export/quantize.py for the arithmetic).
 * Weights, biases and shifts live in flash (SF_PROGMEM); activations in caller-owned SRAM.
 * Every pointer travels with its length; no float anywhere.
 *
 * y[o] = clamp(requant(b[o] + sum_i w[o][i] * x[i], shift[o]), lo, hi)
 * named sf_dense_<input type>_<output type>; hidden activations are uint8 (ReLU). */
#ifndef SF_MLP_H
#define SF_MLP_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    const int8_t *w;      /* flash: n_out rows of n_in */
    const int32_t *b;     /* flash: n_out */
    const uint8_t *shift; /* flash: n_out */
    uint8_t n_in;
    uint8_t n_out;
    int16_t lo;
    int16_t hi;
} sf_layer_t;

void sf_dense_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y);
void sf_dense_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y);
void sf_dense_u8_u8(const sf_layer_t *l, const uint8_t *x, uint8_t *y);
void sf_dense_u8_i16(const sf_layer_t *l, const uint8_t *x, int16_t *y);

/* Rounding arithmetic right shift, then saturation: the requantisation step. */
int16_t sf_requant(int32_t acc, uint8_t shift, int16_t lo, int16_t hi);

#ifdef __cplusplus
}
#endif

#endif /* SF_MLP_H */
