/* Integer-only dense layers; see sf_mlp.h. Bit-exact with export/quantize.py:forward_int. */
#include "sf_mlp.h"

#include "sf_pgm.h"

int16_t sf_requant(int32_t acc, uint8_t shift, int16_t lo, int16_t hi)
{
    if (shift > 0u) {
        acc += (int32_t)1 << (shift - 1u);
        /* whole bytes first: byte moves on an 8-bit core instead of a bit loop */
        while (shift >= 8u) {
            acc >>= 8; /* arithmetic shift of a signed value (gcc, avr-gcc) */
            shift = (uint8_t)(shift - 8u);
        }
        acc >>= shift;
    }
    if (acc < lo) {
        return lo;
    }
    if (acc > hi) {
        return hi;
    }
    return (int16_t)acc;
}

static int32_t row_i16(const sf_layer_t *l, uint8_t o, const int16_t *x)
{
    int32_t acc = SF_READ_I32(&l->b[o]);
    const int8_t *row = l->w + (uint16_t)o * l->n_in;
    for (uint8_t i = 0; i < l->n_in; i++) {
        acc += (int32_t)x[i] * SF_READ_I8(&row[i]);
    }
    return acc;
}

static int32_t row_u8(const sf_layer_t *l, uint8_t o, const uint8_t *x)
{
    int32_t acc = SF_READ_I32(&l->b[o]);
    const int8_t *row = l->w + (uint16_t)o * l->n_in;
    for (uint8_t i = 0; i < l->n_in; i++) {
        /* uint8 x int8 fits int16 (|p| <= 32385): one MULSU on the AVR, then a 32-bit add */
        acc += (int16_t)(x[i] * SF_READ_I8(&row[i]));
    }
    return acc;
}

#define SF_REQ(acc, l, o) sf_requant((acc), SF_READ_U8(&(l)->shift[o]), (l)->lo, (l)->hi)

void sf_dense_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y)
{
    for (uint8_t o = 0; o < l->n_out; o++) {
        y[o] = (uint8_t)SF_REQ(row_i16(l, o, x), l, o);
    }
}

void sf_dense_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y)
{
    for (uint8_t o = 0; o < l->n_out; o++) {
        y[o] = SF_REQ(row_i16(l, o, x), l, o);
    }
}

void sf_dense_u8_u8(const sf_layer_t *l, const uint8_t *x, uint8_t *y)
{
    for (uint8_t o = 0; o < l->n_out; o++) {
        y[o] = (uint8_t)SF_REQ(row_u8(l, o, x), l, o);
    }
}

void sf_dense_u8_i16(const sf_layer_t *l, const uint8_t *x, int16_t *y)
{
    for (uint8_t o = 0; o < l->n_out; o++) {
        y[o] = SF_REQ(row_u8(l, o, x), l, o);
    }
}
