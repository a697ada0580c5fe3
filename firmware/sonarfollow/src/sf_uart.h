/* Minimal polled UART transmitter for telemetry (no buffers in SRAM, no float). */
#ifndef SF_UART_H
#define SF_UART_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

void sf_uart_init(uint32_t baud);
void sf_uart_putc(char c);
void sf_uart_puts(const char *s);      /* string in SRAM */
void sf_uart_puts_P(const char *s);    /* string in flash */
void sf_uart_int(int32_t v);           /* decimal */

#ifdef __cplusplus
}
#endif

#endif /* SF_UART_H */
