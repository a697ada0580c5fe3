/* simavr harness: the real firmware ELF on a simulated ATmega328P at 16 MHz, with two HC-SR04
 * modules modelled at the pin level, in lock step with a controlling process (the Python
 * world) over stdin/stdout.
 *
 *   harness -> world   "B <text>" / "T <fields>"  each telemetry line of the firmware, verbatim
 *   harness -> world   "M <cycle> <pwm_left> <pwm_right>"  at every trigger of the left module
 *                      (the start of a control period): the motor command now applied, read
 *                      back from the pins and registers the board's driver sees (the PWM
 *                      compare registers, the direction pins or the forward/reverse/enable
 *                      pins), in command units [-255, 255]
 *   world -> harness   "E <left_us> <right_us>"  echo widths for this period's two readings:
 *                      > 0 an echo of that width, 0 no echo (echo held high 38 ms, as the
 *                      module does), < 0 a silent module (no echo pulse at all)
 *
 * The harness blocks on its "M" line until the world answers, so simulated time stands still
 * while the world computes. Usage: harness FIRMWARE.elf [max_seconds [uart_fd]]. EOF on stdin
 * ends it. With uart_fd (an open file descriptor, e.g. a pseudo-terminal's master), every byte
 * the firmware's UART sends is also written there, as a real board's serial line would carry it.
 * Built per board (make sim BOARD=<name>: sim/harness-<name>) from the generated board header.
 * A forward/reverse driver with both pins of a side high (a shorted bridge) stops the run.
 *
 * Stack depth: before the first instruction the harness paints the whole SRAM with PAINT (a
 * real chip's SRAM powers up with arbitrary contents; the C runtime then writes .data and
 * clears .bss, and simavr keeps SRAM across a watchdog reset, as the chip does). When the run
 * ends, the longest run of bytes still holding PAINT is the gap no code ever wrote: between the
 * static data and the deepest the stack reached, interrupts included. Its size and where it
 * ends go on stderr just before the last line, "harness: sram never written ..." (sram_report).
 * (.noinit counts as static data because the firmware writes all of it at boot.) */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_cycle_timers.h>
#include <sim_elf.h>

/* pins and registers of the board, generated from sonarfollow/contract/board.py (make BOARD=...) */
#include "sf_contract.h"
#ifndef SF_BOARD_HEADER
#include "sf_board_uno.h"
#else
#include SF_BOARD_HEADER
#endif

#define ECHO_DELAY_US 460.0   /* trigger fall to echo rise of a real module */
#define NO_ECHO_US 38000.0    /* echo held high when nothing returns */
#define F_CPU_MHZ (SF_F_CPU_HZ / 1e6)
#define PAINT 0xC5            /* what SRAM holds at power-on here (any byte the code rarely writes) */

static avr_t *avr;
static avr_irq_t *echo_irq[2];
static double width_us[2];
static int trig_level[2];
static char line[256];
static size_t line_len;

/* SRAM is data space ioend+1 .. ramend (0x100 .. 0x8FF on the ATmega328P) */
static void paint_sram(void)
{
    memset(avr->data + avr->ioend + 1, PAINT, (size_t)(avr->ramend - avr->ioend));
}

/* The longest run of PAINT bytes in SRAM: [gap_lo, gap_hi). The stack grows down from ramend,
 * so it reached ramend - gap_hi + 1 bytes deep. If the deepest bytes the code wrote happen to
 * equal PAINT, the stack reads that many bytes shallower (for a given build always the same
 * bytes: the code is deterministic); painted with 0x00, 0x5A, 0xA3 and 0xFF instead, the
 * builds measured the same depths but for one byte of the S-path's with 0x00. */
static unsigned static_end; /* data address of the ELF's _end (0: not in the ELF's symbols) */

static void find_static_end(const elf_firmware_t *fw)
{
    for (uint32_t i = 0; i < fw->symbolcount; i++) {
        if (fw->symbol[i] && strcmp(fw->symbol[i]->symbol, "_end") == 0) {
            static_end = fw->symbol[i]->addr & 0xFFFFu; /* the ELF's data space is at 0x800000 */
        }
    }
}

static void sram_report(void)
{
    unsigned lo = avr->ioend + 1u, best_lo = lo, best_len = 0, run = 0;
    for (unsigned a = lo; a <= avr->ramend; a++) {
        run = avr->data[a] == PAINT ? run + 1 : 0;
        if (run > best_len) {
            best_len = run;
            best_lo = a + 1 - run;
        }
    }
    unsigned sram = avr->ramend - avr->ioend;
    fprintf(stderr, "harness: sram never written %u B of %u at 0x%04x..0x%04x; static data below %u B, stack above %u B\n",
            best_len, sram, best_lo, best_lo + best_len, best_lo - lo, avr->ramend + 1u - (best_lo + best_len));
    /* In a sound run the gap starts where the static data ends (the linker's _end). Anything
     * else means the stack went down into the static data (the gap found is a hole in the
     * stack's region) or code wrote past its data. */
    if (static_end && best_lo != static_end) {
        fprintf(stderr, "harness: STACK OVERFLOW: the static data ends at 0x%04x (_end) but the never-written gap "
                        "starts at 0x%04x: the stack reached the static data, or code wrote past it\n",
                static_end, best_lo);
    }
}

static avr_cycle_count_t echo_fall(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)when;
    avr_raise_irq(echo_irq[(size_t)param], 0);
    return 0;
}

static avr_cycle_count_t echo_rise(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)when;
    size_t m = (size_t)param;
    avr_raise_irq(echo_irq[m], 1);
    double w = width_us[m] > 0 ? width_us[m] : NO_ECHO_US;
    avr_cycle_timer_register(a, (avr_cycle_count_t)(w * F_CPU_MHZ + 0.5), echo_fall, param);
    return 0;
}

/* simavr's default sleep callback usleep()s to keep the simulation in real time; the world
 * sets the pace here, so a sleeping CPU only fast-forwards simulated time. */
static void no_realtime_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

/* simavr polls a low INT0/INT1 pin every cycle while the pin stays low (its "strict level
 * triggering", on by default and re-armed by every reset), and so stops a sleeping CPU from
 * fast-forwarding: one simulated cycle per step. INT1 is PD3, the left PWM pin, low most of
 * the time. The firmware never enables INT0/INT1 (EIMSK stays 0; the echoes use PCINT2), so
 * the poll can raise nothing it sees; turning it off after each reset changes no instruction
 * the firmware executes. Reset hook: avr_reset calls avr->reset before the peripherals' own
 * resets (which re-arm the poll), so the hook only flags it and the run loop acts after. */
static void (*core_reset)(avr_t *a);
static int reset_seen;
static unsigned long resets;
static unsigned long long steps, sleep_steps, sleep_cycles; /* since the last reset */

static void on_reset(avr_t *a)
{
    if (core_reset) {
        core_reset(a);
    }
    reset_seen = 1;
    resets++;
    steps = sleep_steps = sleep_cycles = 0;
}

static void no_level_poll(void)
{
    for (uint8_t i = 0; i < 2; i++) {
        avr_extint_set_strict_lvl_trig(avr, i, 0);
    }
    reset_seen = 0;
}

/* The last line on stderr, whatever ends the run: where it stopped and how it slept. resets
 * counts the power-on one; the step counts are since the last reset. */
static void summary(int state)
{
    fflush(stdout);
    sram_report();
    fprintf(stderr, "harness: stopped (state %d) at cycle %llu; resets %lu; steps %llu, asleep %llu for %llu cycles\n",
            state, (unsigned long long)avr->cycle, resets, steps, sleep_steps, sleep_cycles);
}

#define PIN_HIGH(role) ((avr->data[SF_PIN_##role##_PORT_ADDR] >> SF_PIN_##role##_BIT) & 1)

/* the compare register, back in command units (contract/board.py Board.command_of) */
static int command_of(uint16_t addr)
{
    unsigned v = avr->data[addr];
#if SF_PWM_REG_BYTES == 2
    v |= (unsigned)avr->data[addr + 1] << 8;
#endif
    return (int)((v * (unsigned)SF_PWM_MAX + SF_PWM_CAP_TOP / 2) / SF_PWM_CAP_TOP);
}

#if SF_DRIVE == SF_DRIVE_DIR_PWM
static int side_pwm(int mag, int dir_high) { return dir_high ? -mag : mag; }
#define PWM_L side_pwm(command_of(SF_PWM_REG_L_ADDR), PIN_HIGH(DIR_L))
#define PWM_R side_pwm(command_of(SF_PWM_REG_R_ADDR), PIN_HIGH(DIR_R))
#elif SF_DRIVE == SF_DRIVE_FWD_REV_EN
/* enable low: every MOSFET off; neither direction pin high: the side is stopped */
static int side_pwm(const char *side, int mag, int fwd, int rev, int en)
{
    if (fwd && rev) {
        fprintf(stderr, "harness: %s forward and reverse pins both high (shorted bridge) at cycle %llu\n", side,
                (unsigned long long)avr->cycle);
        summary(avr->state);
        exit(4);
    }
    return !en ? 0 : fwd ? mag : rev ? -mag : 0;
}
#define PWM_L side_pwm("left", command_of(SF_PWM_REG_L_ADDR), PIN_HIGH(FWD_L), PIN_HIGH(REV_L), PIN_HIGH(EN))
#define PWM_R side_pwm("right", command_of(SF_PWM_REG_R_ADDR), PIN_HIGH(FWD_R), PIN_HIGH(REV_R), PIN_HIGH(EN))
#else
#error "unknown SF_DRIVE"
#endif

static void read_world(void)
{
    char buf[128];
    int pwm_l = PWM_L, pwm_r = PWM_R;
    printf("M %llu %d %d\n", (unsigned long long)avr->cycle, pwm_l, pwm_r);
    fflush(stdout);
    if (!fgets(buf, sizeof buf, stdin)) {
        summary(avr->state);
        exit(0); /* the world hung up */
    }
    if (sscanf(buf, "E %lf %lf", &width_us[0], &width_us[1]) != 2) {
        fprintf(stderr, "harness: expected 'E <left_us> <right_us>', got: %s", buf);
        exit(2);
    }
}

static void trigger_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    size_t m = (size_t)param;
    int was = trig_level[m];
    trig_level[m] = (int)value;
    if (!(was && !value)) {
        return; /* act on the falling edge that ends the trigger pulse */
    }
    if (m == 0) {
        read_world();
    }
    if (width_us[m] >= 0) {
        avr_cycle_timer_register(avr, (avr_cycle_count_t)(ECHO_DELAY_US * F_CPU_MHZ), echo_rise, param);
    }
}

static int uart_fd = -1;

static void uart_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    char c = (char)value;
    if (uart_fd >= 0) {
        while (write(uart_fd, &c, 1) < 0) {
            if (errno != EINTR && errno != EAGAIN) {
                fprintf(stderr, "harness: writing the UART to fd %d: %s\n", uart_fd, strerror(errno));
                uart_fd = -1;
                break;
            }
        }
    }
    if (c == '\n' || line_len == sizeof line - 1) {
        line[line_len] = 0;
        printf("%s\n", line); /* flushed with the next "M" line, before the harness blocks */
        line_len = 0;
    } else {
        line[line_len++] = c;
    }
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s FIRMWARE.elf [max_seconds [uart_fd]]\n", argv[0]);
        return 2;
    }
    double max_s = argc > 2 ? atof(argv[2]) : 3600.0;
    uart_fd = argc > 3 ? atoi(argv[3]) : -1;
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0) {
        fprintf(stderr, "harness: cannot read %s\n", argv[1]);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega328p\n");
        return 2;
    }
    avr_init(avr);
    core_reset = avr->reset;
    avr->reset = on_reset;
    resets = 1; /* the power-on reset, done by avr_init before the hook was in place */
    no_level_poll();
    avr->frequency = SF_F_CPU_HZ;
    avr->log = LOG_ERROR;
    avr->sleep = no_realtime_sleep;
    avr_load_firmware(avr, &fw);
    paint_sram();
    find_static_end(&fw);

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP); /* no console, no usleep on polls */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_hook, NULL);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SF_PIN_TRIG_L_PORT), SF_PIN_TRIG_L_BIT),
                            trigger_hook, (void *)0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SF_PIN_TRIG_R_PORT), SF_PIN_TRIG_R_BIT),
                            trigger_hook, (void *)1);
    echo_irq[0] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SF_PIN_ECHO_L_PORT), SF_PIN_ECHO_L_BIT);
    echo_irq[1] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SF_PIN_ECHO_R_PORT), SF_PIN_ECHO_R_BIT);

    avr_cycle_count_t max_cycles = (avr_cycle_count_t)(max_s * SF_F_CPU_HZ);
    int state = cpu_Running;
    while (state != cpu_Done && state != cpu_Crashed && avr->cycle < max_cycles) {
        avr_cycle_count_t before = avr->cycle;
        int asleep = state == cpu_Sleeping;
        state = avr_run(avr);
        steps++;
        if (asleep) {
            sleep_steps++;
            sleep_cycles += avr->cycle - before;
        }
        if (reset_seen) {
            no_level_poll();
        }
    }
    summary(state);
    return state == cpu_Crashed ? 3 : 0;
}
