/* What the simavr benches share: their UART output (polled, 115,200 baud at 16 MHz) and Timer1
 * at clk/1 for exact cycle counts, with interrupts off. Included by kernel.c and profile.c. */
#ifndef SF_BENCH_IO_H
#define SF_BENCH_IO_H

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>

static void put(char c)
{
    while (!(UCSR0A & (1u << UDRE0))) {
    }
    UDR0 = (uint8_t)c;
}

static void put_int(int32_t v)
{
    char buf[12];
    uint8_t n = 0;
    uint32_t u = v < 0 ? (uint32_t)(-v) : (uint32_t)v;
    do {
        buf[n++] = (char)('0' + u % 10u);
        u /= 10u;
    } while (u);
    put(' ');
    if (v < 0) {
        put('-');
    }
    while (n) {
        put(buf[--n]);
    }
}

/* interrupts off, the UART's transmitter on, Timer1 counting every clock */
static void bench_io_init(void)
{
    cli();
    UBRR0 = 8;
    UCSR0B = (uint8_t)(1u << TXEN0);
    TCCR1A = 0;
    TCCR1B = (uint8_t)(1u << CS10);
}

/* the end marker, then sleep with interrupts off: simavr ends the run */
static void bench_io_done(void)
{
    put('D');
    put('\n');
    sleep_mode();
}

#endif
