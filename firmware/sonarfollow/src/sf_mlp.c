/* Integer-only dense layers; see sf_mlp.h. Bit-exact with export/quantize.py:forward_int.
 * The inner products have a hand-scheduled AVR version (LPM Z+ / MUL / 32-bit add) and a
 * portable C version that computes the same integers. */
#include "sf_mlp.h"

#include "sf_pgm.h"

int16_t sf_requant(int32_t acc, uint8_t shift, int16_t lo, int16_t hi)
{
    /* floor(acc / 2^s) as whole-byte moves, then at most 7 single-bit shifts on 16 bits (the
     * rounding half-step is already in the bias). Saturating to int16 between the two is exact
     * because the final bounds lie in [-256, 255] = [INT16_MIN >> 7, INT16_MAX >> 7]. */
    switch (shift >> 3) {
    case 0: break;
    case 1: acc >>= 8; break; /* arithmetic shifts of signed values (gcc, avr-gcc) */
    case 2: acc >>= 16; break;
    default: acc >>= 24; break;
    }
    int16_t t;
    if (acc > INT16_MAX) {
        t = INT16_MAX;
    } else if (acc < INT16_MIN) {
        t = INT16_MIN;
    } else {
        t = (int16_t)acc;
    }
    t = (int16_t)(t >> (shift & 7u));
    if (t < lo) {
        return lo;
    }
    if (t > hi) {
        return hi;
    }
    return t;
}

/* sum_i wu[i] * x[i] over n uint8 inputs (n >= 1); *row advances past the row. */
static inline __attribute__((always_inline)) uint32_t dot_u8(const uint8_t **row, const uint8_t *x, uint8_t n)
{
    const uint8_t *wu = *row;
    uint32_t acc = 0;
#ifdef __AVR__
    uint8_t w, a;
    const uint8_t zero = 0;
    __asm__ volatile(
        "1:                     \n\t"
        "lpm  %[w], Z+          \n\t"
        "ld   %[a], X+          \n\t"
        "mul  %[w], %[a]        \n\t"
        "add  %A[acc], r0       \n\t"
        "adc  %B[acc], r1       \n\t"
        "adc  %C[acc], %[zero]  \n\t"
        "adc  %D[acc], %[zero]  \n\t"
        "dec  %[n]              \n\t"
        "brne 1b                \n\t"
        "clr  r1                \n\t"
        : [acc] "+r"(acc), [w] "=&r"(w), [a] "=&r"(a), [n] "+r"(n), "+z"(wu), "+x"(x)
        : [zero] "r"(zero)
        : "r0");
#else
    for (uint8_t i = 0; i < n; i++) {
        acc += (uint32_t)SF_READ_U8(&wu[i]) * x[i];
    }
    wu += n;
#endif
    *row = wu;
    return acc;
}

/* sum_i wu[i] * x[i] over n int16 inputs (n >= 1), two's complement; *row advances. */
static inline __attribute__((always_inline)) int32_t dot_i16(const uint8_t **row, const int16_t *x, uint8_t n)
{
    const uint8_t *wu = *row;
#ifdef __AVR__
    uint32_t acc = 0;
    uint8_t w, lo, hi;
    const uint8_t zero = 0;
    __asm__ volatile(
        "1:                     \n\t"
        "lpm  %[w], Z+          \n\t"
        "ld   %[lo], X+         \n\t"
        "ld   %[hi], X+         \n\t"
        "mul  %[w], %[lo]       \n\t" /* unsigned low byte x weight */
        "add  %A[acc], r0       \n\t"
        "adc  %B[acc], r1       \n\t"
        "adc  %C[acc], %[zero]  \n\t"
        "adc  %D[acc], %[zero]  \n\t"
        "mulsu %[hi], %[w]      \n\t" /* signed high byte x weight, added 8 bits up */
        "add  %B[acc], r0       \n\t"
        "adc  %C[acc], r1       \n\t"
        "adc  %D[acc], %[zero]  \n\t"
        "sbrc r1, 7             \n\t" /* sign-extend the high product into byte D */
        "dec  %D[acc]           \n\t"
        "dec  %[n]              \n\t"
        "brne 1b                \n\t"
        "clr  r1                \n\t"
        : [acc] "+r"(acc), [w] "=&a"(w), [lo] "=&r"(lo), [hi] "=&a"(hi), [n] "+r"(n), "+z"(wu), "+x"(x)
        : [zero] "r"(zero)
        : "r0");
    *row = wu;
    return (int32_t)acc;
#else
    int32_t acc = 0;
    for (uint8_t i = 0; i < n; i++) {
        acc += (int32_t)SF_READ_U8(&wu[i]) * x[i];
    }
    *row = wu + n;
    return acc;
#endif
}

static int32_t sum_u8(const uint8_t *x, uint8_t n)
{
    int32_t s = 0;
    for (uint8_t i = 0; i < n; i++) {
        s += x[i];
    }
    return s;
}

static int32_t sum_i16(const int16_t *x, uint8_t n)
{
    int32_t s = 0;
    for (uint8_t i = 0; i < n; i++) {
        s += x[i];
    }
    return s;
}

/* One layer: the rows' dot products, bias, offset correction and requantisation, walking the
 * flash arrays with pointers (rows are contiguous, so each dot product leaves the pointer at
 * the next row). DOT and SUM pick the input type, Y_T the output type. */
#define SF_DENSE(NAME, X_T, Y_T, DOT, SUM)                                               \
    void NAME(const sf_layer_t *l, const X_T *x, Y_T *y)                                 \
    {                                                                                    \
        const uint8_t *w = l->wu;                                                        \
        const int32_t *b = l->b;                                                         \
        const uint8_t *s = l->shift;                                                     \
        const uint8_t n_in = l->n_in;                                                    \
        const int16_t lo = l->lo, hi = l->hi;                                            \
        const int32_t off = 128 * SUM(x, n_in);                                          \
        for (uint8_t o = l->n_out; o > 0u; o--) {                                        \
            int32_t acc = SF_READ_I32(b) - off + (int32_t)DOT(&w, x, n_in);              \
            *y++ = (Y_T)sf_requant(acc, SF_READ_U8(s), lo, hi);                          \
            b++;                                                                         \
            s++;                                                                         \
        }                                                                                \
    }

SF_DENSE(sf_dense_i16_u8, int16_t, uint8_t, dot_i16, sum_i16)
SF_DENSE(sf_dense_i16_i16, int16_t, int16_t, dot_i16, sum_i16)
SF_DENSE(sf_dense_u8_u8, uint8_t, uint8_t, dot_u8, sum_u8)
SF_DENSE(sf_dense_u8_i16, uint8_t, int16_t, dot_u8, sum_u8)
