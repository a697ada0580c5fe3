#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/interrupt.h>
#include <stdio.h>
#include <stdint.h>
#include "sf_mlp.h"
/* Candidates for the requantisation step, timed with Timer1 at clk/1 on the ATmega328P
 * (run: make -C firmware bench-requant; it prints through simavr's UART console). */
static int uart_putchar(char c, FILE *s) { (void)s; while (!(UCSR0A & (1<<UDRE0))); UDR0 = (uint8_t)c; return 0; }
static FILE out = FDEV_SETUP_STREAM(uart_putchar, NULL, _FDEV_SETUP_WRITE);
volatile int32_t vacc = 123456789; volatile int16_t sink; volatile uint8_t vs = 21; volatile int32_t vm = 1518500250;
__attribute__((noinline)) int16_t req_mul64(int32_t acc, int32_t m, uint8_t s) {  /* TFLite-style: (acc * m) >> (31 + s) */
    int64_t p = (int64_t)acc * m; int32_t r = (int32_t)((p + ((int64_t)1 << (30 + s))) >> (31 + s));
    return r > 255 ? 255 : (r < -255 ? -255 : (int16_t)r); }
__attribute__((noinline)) int16_t req_mul16(int32_t acc, int16_t m, uint8_t pre, uint8_t s) { /* pre-shift to 16 bits, 16x16 */
    int32_t t = acc >> pre; if (t > 32767) t = 32767; if (t < -32768) t = -32768;
    int32_t r = ((int32_t)(int16_t)t * m) >> s; return r > 255 ? 255 : (r < -255 ? -255 : (int16_t)r); }
#define T(expr) ({ TCNT1 = 0; expr; TCNT1; })
int main(void) {
  UBRR0 = 8; UCSR0B = (1<<TXEN0); stdout = &out; TCCR1A = 0; TCCR1B = (1<<CS10);
  uint16_t a = T(sink = sf_requant(vacc, vs, -255, 255));
  uint16_t b = T(sink = req_mul64(vacc, vm, vs));
  uint16_t c = T(sink = req_mul16(vacc, (int16_t)vm, vs, 14));
  uint16_t z = T(sink = 0);
  printf("requant cycles (incl. %u overhead): shift %u, int64 multiply %u, 16-bit multiply %u\n", z, a, b, c);
  cli(); sleep_mode();
}
