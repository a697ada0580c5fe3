/* The exported policy's layers in order; the model itself is the generated sf_policy_data.h.
 * Integrity at boot: a CRC-32 over every model byte in flash (weights, row records, golden
 * vectors, the layer table's dimensions) against the exporter's, the layer table's pointers,
 * then the golden vectors bit for bit. */
#include "sf_policy.h"

#include <stddef.h>

#include "sf_mlp.h"
#include "sf_pgm.h"
#define SF_POLICY_DATA_IMPL
#if __has_include("sf_policy_data.h")
#include "sf_policy_data.h" /* an export on the include path (make POLICY=...) */
#else
#include "generated/sf_policy_data.h" /* the shipped export */
#endif

_Static_assert(SF_POLICY_N_IN <= SF_MLP_MAX_COLS && SF_POLICY_MAX_HIDDEN <= SF_MLP_MAX_COLS,
               "a layer has more inputs than the kernel's 8-bit end test allows");
_Static_assert(SF_POLICY_MAX_HIDDEN <= SF_MLP_MAX_ROWS && SF_POLICY_N_OUT <= SF_MLP_MAX_ROWS,
               "a layer has more rows than the kernel's accumulator buffer");

_Static_assert(SF_POLICY_MODEL_BYTES <= 65535u, "model regions are read with 16-bit lengths");
_Static_assert((uint32_t)SF_POLICY_N_GOLDEN * SF_POLICY_N_IN <= 32767u &&
                   (uint32_t)SF_POLICY_N_GOLDEN * SF_POLICY_N_OUT <= 32767u,
               "golden vector indices are 16-bit");

/* The layer table's dimensions in CRC order (export/cgen.py:model_regions: n_in, n_out, then lo
 * and hi little-endian) are its bytes from n_in on, on the AVR and on the (little-endian) hosts. */
#define SF_LAYER_DIM_BYTES 6u
_Static_assert(offsetof(sf_layer_t, n_out) == offsetof(sf_layer_t, n_in) + 1u &&
                   offsetof(sf_layer_t, lo) == offsetof(sf_layer_t, n_in) + 2u &&
                   offsetof(sf_layer_t, hi) == offsetof(sf_layer_t, n_in) + 4u && sizeof(int16_t) == 2u,
               "the CRC reads the layer dimensions as six consecutive bytes");
_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the CRC reads lo and hi as little-endian bytes");

uint8_t sf_policy_n_in(void) { return SF_POLICY_N_IN; }
uint8_t sf_policy_n_out(void) { return SF_POLICY_N_OUT; }

int8_t sf_policy_run(const int16_t *in, uint8_t n_in, int16_t *out, uint8_t n_out)
{
    if (n_in != SF_POLICY_N_IN || n_out != SF_POLICY_N_OUT) {
        return SF_ERR_SIZE;
    }
    sf_policy_forward(in, out); /* generated: the chain of sf_dense_* calls */
    return SF_OK;
}

/* CRC-32 (IEEE 802.3, reflected, zlib's), bitwise: no table in flash, ~0.1 ms per byte. */
/* (noinline: one copy; gcc would put one in each of its two callers) */
static __attribute__((noinline)) uint32_t crc32_byte(uint32_t c, uint8_t b)
{
    c ^= b;
    for (uint8_t k = 0; k < 8; k++) {
        const uint8_t lsb = (uint8_t)(c & 1u);
        c >>= 1;
        if (lsb) { /* (a branch: half the code of a 32-bit mask on the AVR) */
            c ^= 0xEDB88320UL;
        }
    }
    return c;
}

static uint32_t crc32_flash(uint32_t c, const uint8_t *p, uint16_t n)
{
    for (uint16_t i = 0; i < n; i++) {
        c = crc32_byte(c, SF_READ_U8(p + i));
    }
    return c;
}

/* the flash arrays in CRC order, as a table in flash (one call in a loop, not one per array) */
typedef struct {
    const void *p;
    uint16_t n;
} sf_region_t;
#define SF_CRC_REGION(a) {(a), (uint16_t)sizeof(a)},
static const sf_region_t sf_regions[] SF_PROGMEM = {SF_POLICY_REGIONS(SF_CRC_REGION)};

uint32_t sf_policy_crc32(void)
{
    uint32_t c = 0xFFFFFFFFUL;
    for (uint8_t i = 0; i < sizeof(sf_regions) / sizeof(sf_regions[0]); i++) {
        c = crc32_flash(c, (const uint8_t *)SF_READ_PTR(&sf_regions[i].p), SF_READ_U16(&sf_regions[i].n));
    }
    for (uint8_t i = 0; i < SF_POLICY_N_LAYERS; i++) {
        const uint8_t *d = &sf_layers[i].n_in; /* n_in, n_out, lo, hi: six bytes in a row (asserted above) */
        for (uint8_t k = 0; k < SF_LAYER_DIM_BYTES; k++) {
            c = crc32_byte(c, d[k]);
        }
    }
    return ~c;
}

int8_t sf_policy_selftest(void)
{
    /* the checksum first: a corrupted dimension must not steer the golden runs out of bounds */
    if (sf_policy_crc32() != SF_POLICY_CRC32 || !SF_POLICY_LAYERS_POINT_RIGHT()) {
        return SF_ERR_CRC;
    }
    static int16_t in[SF_POLICY_N_IN]; /* static: no stack frame to set up (-36 B of flash) */
    static int16_t out[SF_POLICY_N_OUT];
    for (uint8_t g = 0; g < SF_POLICY_N_GOLDEN; g++) {
        for (uint8_t i = 0; i < SF_POLICY_N_IN; i++) {
            in[i] = SF_READ_I16(&sf_golden_in[(uint16_t)g * SF_POLICY_N_IN + i]);
        }
        sf_policy_forward(in, out);
        for (uint8_t o = 0; o < SF_POLICY_N_OUT; o++) {
            if (out[o] != SF_READ_I16(&sf_golden_out[(uint16_t)g * SF_POLICY_N_OUT + o])) {
                return SF_ERR_SELFTEST;
            }
        }
    }
    return SF_OK;
}

#ifdef SF_HOST_TEST
/* The i-th model byte in CRC order (a writable build, -DSF_MODEL_CONST=), for the test that
 * corrupts each in turn; NULL past the end. */
#define SF_BYTE_REGION(a)                                                                        \
    if (i < sizeof(a)) {                                                                         \
        return (uint8_t *)(a) + i;                                                               \
    }                                                                                            \
    i -= (uint32_t)sizeof(a);

uint8_t *sf_policy_model_byte(uint32_t i)
{
    SF_POLICY_REGIONS(SF_BYTE_REGION)
    for (uint8_t k = 0; k < SF_POLICY_N_LAYERS; k++) {
        sf_layer_t *l = &sf_layers[k];
        uint8_t *dims[6] = {&l->n_in, &l->n_out, (uint8_t *)&l->lo, (uint8_t *)&l->lo + 1, (uint8_t *)&l->hi,
                            (uint8_t *)&l->hi + 1}; /* little-endian host, as the AVR */
        if (i < 6u) {
            return dims[i];
        }
        i -= 6u;
    }
    return 0;
}
#endif
