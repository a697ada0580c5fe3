/* Flash-resident constant data, readable on the AVR and on a host build alike.
 * On AVR, data marked SF_PROGMEM stays in flash (not copied to SRAM) and is read with
 * pgm_read_*; on the host the same macros are plain loads, so one source serves both. */
#ifndef SF_PGM_H
#define SF_PGM_H

#include <stdint.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define SF_PROGMEM PROGMEM
#define SF_READ_I8(p) ((int8_t)pgm_read_byte(p))
#define SF_READ_U8(p) ((uint8_t)pgm_read_byte(p))
#define SF_READ_I16(p) ((int16_t)pgm_read_word(p))
#define SF_READ_I32(p) ((int32_t)pgm_read_dword(p))
#define SF_READ_U16(p) ((uint16_t)pgm_read_word(p))
#define SF_READ_PTR(p) ((const void *)pgm_read_word(p)) /* a pointer stored in flash (16 bits) */
#else
#define SF_PROGMEM
#define SF_READ_I8(p) (*(const int8_t *)(p))
#define SF_READ_U8(p) (*(const uint8_t *)(p))
#define SF_READ_I16(p) (*(const int16_t *)(p))
#define SF_READ_I32(p) (*(const int32_t *)(p))
#define SF_READ_U16(p) (*(const uint16_t *)(p))
#define SF_READ_PTR(p) (*(const void *const *)(p))
#endif

/* The model's arrays are const (in flash on the AVR); the host corruption test builds them
 * writable with -DSF_MODEL_CONST= to flip their bytes one by one. */
#ifndef SF_MODEL_CONST
#define SF_MODEL_CONST const
#endif

#endif /* SF_PGM_H */
