#include "sf_uart.h"

#include <avr/io.h>
#include <avr/pgmspace.h>

void sf_uart_init(uint32_t baud)
{
    uint16_t ubrr = (uint16_t)((F_CPU / 8UL + baud / 2UL) / baud - 1UL);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0A = (uint8_t)((1u << U2X0) | (1u << TXC0)); /* double speed; clear TXC0 */
    UCSR0B = (uint8_t)(1u << TXEN0);
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00));
}

static uint8_t s_tx_busy;

void sf_uart_putc(char c)
{
    /* Wait for the previous byte to be fully sent (TXC0) rather than for the data register
     * (UDRE0): one bit time slower per byte, but a line is then on the wire when the last
     * call returns, and simavr (which loses UDRE0 when the core's init() disables TXEN)
     * behaves like the chip. */
    if (s_tx_busy) {
        while (!(UCSR0A & (1u << TXC0))) {
        }
    }
    UCSR0A = (uint8_t)((1u << U2X0) | (1u << TXC0)); /* writing 1 clears TXC0 */
    UDR0 = (uint8_t)c;
    s_tx_busy = 1;
}

void sf_uart_puts(const char *s)
{
    while (*s) {
        sf_uart_putc(*s++);
    }
}

void sf_uart_puts_P(const char *s)
{
    char c;
    while ((c = (char)pgm_read_byte(s++)) != 0) {
        sf_uart_putc(c);
    }
}

void sf_uart_int(int32_t v)
{
    char buf[11];
    uint8_t n = 0;
    uint32_t u;
    if (v < 0) {
        sf_uart_putc('-');
        u = (uint32_t)(-(v + 1)) + 1u;
    } else {
        u = (uint32_t)v;
    }
    do {
        buf[n++] = (char)('0' + (uint8_t)(u % 10u));
        u /= 10u;
    } while (u && n < sizeof buf);
    while (n) {
        sf_uart_putc(buf[--n]);
    }
}
