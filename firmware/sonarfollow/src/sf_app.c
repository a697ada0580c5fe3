/* sonarfollow firmware: read both sonars in turn, build the env's observation, run the
 * controller, drive the motors; fail-safe and telemetry. The schedule matches the env: the
 * left module fires at the start of a period, the right one SF_SECOND_SONAR_MS later, and the
 * action computed from them is applied at the start of the next period. */
#include "sf_app.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "sf_config.h"
#include "sf_motor.h"
#include "sf_sonar.h"
#include "sf_uart.h"
#if SF_CONTROLLER == SF_CONTROLLER_POLICY || SF_FALLBACK == SF_FALLBACK_SPATH
#include "sf_policy.h"
#endif
#include "sf_inputs.h" /* the policy's dimensions and observation (sf_policy_dims.h) */
#if SF_CONTROLLER == SF_CONTROLLER_SPATH || SF_FALLBACK == SF_FALLBACK_SPATH
#include "sf_spath.h"
#endif

#if SF_CONTROLLER == SF_CONTROLLER_POLICY
#if SF_POLICY_MAX_TICKS != SF_MAX_TICKS
#error "the exported policy was made for another sonar range (SF_POLICY_MAX_TICKS)"
#endif
#if SF_OBS_N != SF_POLICY_N_IN
#error "the policy header's observation (SF_OBS_FEATURES) does not match its input size"
#endif
#endif

#if SF_BRINGUP
#define SF_BRINGUP_TAG " bringup=1"
#else
#define SF_BRINGUP_TAG ""
#endif

enum { MODE_RUN = 0, MODE_WAIT_FIRST = 1, MODE_SONAR_FAULT = 2, MODE_LOST = 3, MODE_SELFTEST_FAIL = 4 };

#if SF_CONTROLLER == SF_CONTROLLER_POLICY
static sf_inputs_t s_in; /* reading history and echo memory, as the env builds them */
#endif
static int16_t s_pwm[2];                /* computed last period, applied at this period's start */
static uint8_t s_mode = MODE_WAIT_FIRST;
static uint8_t s_started;
static uint16_t s_silent_ms, s_lost_ms;
static uint32_t s_next_us; /* start of the next period, micros() */
static uint16_t s_seq;
static sf_reading_t s_read[2];
static uint16_t s_infer_cycles, s_step_cycles;

/* Reset cause. After a watchdog reset the watchdog stays on (at its shortest timeout) until
 * disabled: do it first thing, before the core's init() (the Uno's bootloader does too; this
 * also covers a board flashed over ISP), and keep MCUSR for the boot line. The Uno's stock
 * bootloader clears MCUSR before the sketch starts, so MCUSR alone says nothing there: the
 * watchdog runs in interrupt-then-reset mode, and its interrupt (the first timeout) stops the
 * motors and leaves a marker in .noinit SRAM, which no reset clears and the bootloader does not
 * touch on its way to the sketch, then lets the reset follow. At boot: the marker -> watchdog;
 * else the MCUSR bits when there are any; else "unknown(bootloader)" -- power-on, the reset
 * button or a brown-out after a bootloader cannot be told apart. */
#define SF_WDT_MAGIC 0xC0DEu
static uint8_t s_reset_cause __attribute__((section(".noinit")));
static uint16_t s_wdt_marker __attribute__((section(".noinit")));
static uint16_t s_wdt_marker_inv __attribute__((section(".noinit"))); /* ~marker: garbage matches 1 in 2^32 */
void sf_early_init(void) __attribute__((naked, used, section(".init3")));
void sf_early_init(void)
{
#ifdef SF_TEST_CLEAR_MCUSR
    MCUSR = 0; /* what the Uno's bootloader does before jumping to the sketch */
#endif
    s_reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
    /* .bss is cleared after .init3: keep the marker's verdict in the .noinit byte's spare bit */
    if (s_wdt_marker == SF_WDT_MAGIC && s_wdt_marker_inv == (uint16_t)~SF_WDT_MAGIC) {
        s_reset_cause |= 0x80u;
    }
    s_wdt_marker = 0;
    s_wdt_marker_inv = 0;
}

/* The first watchdog timeout: the loop is hung. Motors off, mark, and reset at once. */
ISR(WDT_vect)
{
    sf_motor_set(0, 0);
    s_wdt_marker = SF_WDT_MAGIC;
    s_wdt_marker_inv = (uint16_t)~SF_WDT_MAGIC;
    wdt_enable(WDTO_15MS); /* system reset only, 15 ms from now */
    for (;;) {
    }
}

static void watchdog_start(void)
{
    wdt_enable(SF_WATCHDOG);
    WDTCSR |= (uint8_t)(1u << WDIE); /* interrupt first, then reset (WDIE needs no timed sequence) */
}

static void put_reset_cause(void)
{
    if (s_reset_cause & 0x80u) {
        sf_uart_puts_P(PSTR(" reset=watchdog"));
    } else if (s_reset_cause & (1u << WDRF)) {
        sf_uart_puts_P(PSTR(" reset=watchdog(no-marker)")); /* hung with interrupts off */
    } else if (s_reset_cause & (1u << BORF)) {
        sf_uart_puts_P(PSTR(" reset=brown-out"));
    } else if (s_reset_cause & (1u << EXTRF)) {
        sf_uart_puts_P(PSTR(" reset=external"));
    } else if (s_reset_cause & (1u << PORF)) {
        sf_uart_puts_P(PSTR(" reset=power-on"));
    } else {
        sf_uart_puts_P(PSTR(" reset=unknown(bootloader)"));
    }
}

#if SF_CONTROLLER == SF_CONTROLLER_POLICY
static void put_hex32(uint32_t v)
{
    for (int8_t k = 28; k >= 0; k = (int8_t)(k - 4)) {
        uint8_t d = (uint8_t)((v >> k) & 15u);
        sf_uart_putc((char)(d < 10u ? (uint8_t)('0' + d) : (uint8_t)('a' - 10u + d)));
    }
}
#endif

/* Sleep until t_us (micros()): in idle sleep while the 1 ms Timer0 tick can still wake us in
 * time, then poll the last stretch, so periods start to a few microseconds. */
static void sleep_until(uint32_t t_us)
{
    while ((int32_t)(t_us - micros()) > 1100) {
        sleep_mode();
    }
    while ((int32_t)(micros() - t_us) < 0) {
    }
}

/* CPU cycle counter for the telemetry, on the board's SF_CYCLE_TIMER (never its PWM timer).
 * Timer1: 16-bit at clk/1. Timer2: 8-bit at clk/8, its overflows counted in s_cyc_hi while a
 * measurement runs (resolution 8 cycles). Either saturates at 0xFFFF. */
#if SF_CYCLE_TIMER == 1
static void cycles_init(void)
{
    TCCR1A = 0;
    TCCR1B = (uint8_t)(1u << CS10);
}

static void cycles_start(void)
{
    TCNT1 = 0;
    TIFR1 = (uint8_t)(1u << TOV1);
}

static uint16_t cycles_now(void)
{
    uint16_t c = TCNT1;
    return (TIFR1 & (1u << TOV1)) ? 0xFFFFu : c;
}

static uint16_t cycles_stop(void) { return cycles_now(); }
#elif SF_CYCLE_TIMER == 2
static volatile uint8_t s_cyc_hi;

ISR(TIMER2_OVF_vect)
{
    if (s_cyc_hi != 0xFFu) {
        s_cyc_hi++;
    }
}

static void cycles_init(void)
{
    TIMSK2 = 0;
    TCCR2A = 0; /* normal mode */
    TCCR2B = (uint8_t)(1u << CS21); /* clk/8 */
}

static void cycles_start(void)
{
    uint8_t sreg = SREG;
    cli();
    TCNT2 = 0;
    s_cyc_hi = 0;
    TIFR2 = (uint8_t)(1u << TOV2);
    TIMSK2 = (uint8_t)(1u << TOIE2);
    SREG = sreg;
}

static uint16_t cycles_now(void)
{
    uint8_t sreg = SREG;
    cli();
    uint8_t lo = TCNT2;
    uint8_t hi = s_cyc_hi;
    if ((TIFR2 & (1u << TOV2)) && lo < 128u) {
        hi = (uint8_t)(hi + (hi != 0xFFu)); /* overflowed after cli, before the read */
    }
    SREG = sreg;
    return hi >= 32u ? 0xFFFFu : (uint16_t)((((uint16_t)hi << 8) | lo) << 3);
}

static uint16_t cycles_stop(void)
{
    uint16_t c = cycles_now();
    TIMSK2 = 0;
    return c;
}
#else
#error "SF_CYCLE_TIMER must be 1 or 2 (see sonarfollow/contract/board.py Board.cycle_timer)"
#endif

#if !SF_BRINGUP /* the controller's telemetry and control step (bring-up has its own period) */
static void telemetry(void)
{
    /* T seq ticksL ticksR statusL statusR pwmL pwmR mode infer_cycles step_cycles */
    sf_uart_putc('T');
    const int32_t f[] = {s_seq, s_read[0].ticks, s_read[1].ticks, s_read[0].status, s_read[1].status,
                         s_pwm[0], s_pwm[1], s_mode, s_infer_cycles, s_step_cycles};
    for (uint8_t i = 0; i < sizeof f / sizeof f[0]; i++) {
        sf_uart_putc(' ');
        sf_uart_int(f[i]);
    }
    sf_uart_putc('\n');
}

#endif

void sf_app_setup(void)
{
    sf_motor_init(); /* motors off from reset until the first valid reading */
    sf_uart_init(SF_TELEMETRY_BAUD);
    sf_sonar_init();
    cycles_init();
#if SF_CONTROLLER == SF_CONTROLLER_POLICY
    sf_inputs_reset(&s_in, SF_MAX_TICKS);
#endif
#if SF_CONTROLLER == SF_CONTROLLER_SPATH || SF_FALLBACK == SF_FALLBACK_SPATH
    sf_spath_reset();
#endif
    /* the board first (the host reads it from the ELF too: agents/firmware_agent.py board_of_elf) */
    sf_uart_puts_P(PSTR("B sonarfollow board=" SF_BOARD_NAME SF_BRINGUP_TAG " ctrl="));
#if SF_CONTROLLER == SF_CONTROLLER_POLICY
    /* model= the CRC-32 of the model bytes as read from flash now (the export's when intact) */
    sf_uart_puts_P(PSTR("policy model="));
    put_hex32(sf_policy_crc32());
    sf_uart_puts_P(PSTR(" selftest="));
    int8_t st = sf_policy_selftest();
    if (st != SF_OK) {
        s_mode = MODE_SELFTEST_FAIL; /* refuse to drive: the flashed model is not what was exported */
        sf_uart_puts_P(st == SF_ERR_CRC ? PSTR("FAIL(crc)") : PSTR("FAIL(golden)"));
    } else {
        sf_uart_puts_P(PSTR("ok"));
    }
#else
    sf_uart_puts_P(PSTR("s-path"));
#endif
    put_reset_cause();
    sf_uart_putc('\n');
    watchdog_start();
    s_next_us = micros();
}

#if !SF_BRINGUP
static void fallback(int16_t pwm[2])
{
#if SF_FALLBACK == SF_FALLBACK_SPATH
    sf_spath_step(s_read[0].status == SF_SONAR_OK ? s_read[0].ticks : SF_NO_ECHO,
                  s_read[1].status == SF_SONAR_OK ? s_read[1].ticks : SF_NO_ECHO, pwm);
#else
    pwm[0] = 0;
    pwm[1] = 0;
#endif
}

static void control(void)
{
    cycles_start();
    /* health */
    uint8_t silent = s_read[0].status == SF_SONAR_SILENT || s_read[1].status == SF_SONAR_SILENT;
    uint8_t echo = s_read[0].status == SF_SONAR_OK || s_read[1].status == SF_SONAR_OK;
    s_silent_ms = silent ? (uint16_t)(s_silent_ms < 60000u ? s_silent_ms + SF_CONTROL_PERIOD_MS : s_silent_ms) : 0u;
    s_lost_ms = echo ? 0u : (uint16_t)(s_lost_ms < 60000u ? s_lost_ms + SF_CONTROL_PERIOD_MS : s_lost_ms);
    if (!silent) {
        s_started = 1;
    }
#if SF_CONTROLLER == SF_CONTROLLER_POLICY
    /* the inputs' memory, as the env builds it (contract/features.py InputState) */
    sf_inputs_push(&s_in, s_read[0].status == SF_SONAR_OK ? s_read[0].ticks : SF_NO_ECHO,
                   s_read[1].status == SF_SONAR_OK ? s_read[1].ticks : SF_NO_ECHO, SF_MAX_TICKS);
#endif
    int16_t pwm[2] = {0, 0};
    if (s_mode == MODE_SELFTEST_FAIL) {
        /* stays stopped */
    } else if (!s_started) {
        s_mode = MODE_WAIT_FIRST;
    } else if (s_silent_ms >= SF_SONAR_FAULT_MS) {
        s_mode = MODE_SONAR_FAULT;
        fallback(pwm);
#if SF_LOST_TARGET_MS > 0
    } else if (s_lost_ms >= SF_LOST_TARGET_MS) {
        s_mode = MODE_LOST;
        fallback(pwm);
#endif
    } else {
        s_mode = MODE_RUN;
#if SF_CONTROLLER == SF_CONTROLLER_POLICY
        int16_t in[SF_POLICY_N_IN];
        uint8_t n = 0;
#define SF_FEAT_BUILD(kind, side, lag, raw_max, gain) in[n++] = kind(&s_in, s_pwm, side, lag, raw_max, gain);
        SF_OBS_FEATURES(SF_FEAT_BUILD)
#undef SF_FEAT_BUILD
        uint16_t t0 = cycles_now();
        sf_policy_run(in, SF_POLICY_N_IN, pwm, SF_POLICY_N_OUT);
        s_infer_cycles = (uint16_t)(cycles_now() - t0);
#else
        uint16_t t0 = cycles_now();
        sf_spath_step(s_read[0].status == SF_SONAR_OK ? s_read[0].ticks : SF_NO_ECHO,
                      s_read[1].status == SF_SONAR_OK ? s_read[1].ticks : SF_NO_ECHO, pwm);
        s_infer_cycles = (uint16_t)(cycles_now() - t0);
#endif
    }
    s_pwm[0] = pwm[0];
    s_pwm[1] = pwm[1];
    s_step_cycles = cycles_stop();
}

#endif

#if SF_BRINGUP
/* Bring-up (make BRINGUP=1): wiring checks printed over the serial line instead of the
 * controller. Wheels off the ground. Step 0..3 drives one side in one direction for
 * SF_BRINGUP_STEP_PERIODS (left forward, left reverse, right forward, right reverse: the user
 * watches which wheels turn which way); step 4 reads both sonars for SF_BRINGUP_SONAR_PERIODS
 * (cover one module, then the other: the covered one must read short) and ends with a verdict
 * per module; then it starts over. Both modules fire every period, on the normal schedule. */
static uint8_t s_bu_step;
static uint16_t s_bu_n;
static uint16_t s_bu_count[2][3]; /* per module, per status */
static uint16_t s_bu_min[2], s_bu_max[2];

static void bu_pin(const char *name, uint8_t pin)
{
    sf_uart_putc(' ');
    sf_uart_puts_P(name);
    sf_uart_putc('=');
    sf_uart_int(pin);
}

static void bu_side(uint8_t m)
{
    sf_uart_puts_P(m ? PSTR(" right") : PSTR(" left"));
}

static void bu_start_step(void)
{
    sf_uart_puts_P(PSTR("W step="));
    sf_uart_int(s_bu_step);
    if (s_bu_step < 4u) {
        uint8_t m = (uint8_t)(s_bu_step >> 1), rev = (uint8_t)(s_bu_step & 1u);
        sf_uart_puts_P(PSTR(" motor"));
        bu_side(m);
        sf_uart_puts_P(rev ? PSTR(" reverse") : PSTR(" forward"));
        sf_uart_puts_P(PSTR(" pwm="));
        sf_uart_int(rev ? -SF_BRINGUP_PWM : SF_BRINGUP_PWM);
#if SF_DRIVE == SF_DRIVE_DIR_PWM
        bu_pin(PSTR("dir"), m ? SF_PIN_DIR_R : SF_PIN_DIR_L);
#else
        bu_pin(rev ? PSTR("rev") : PSTR("fwd"), m ? (rev ? SF_PIN_REV_R : SF_PIN_FWD_R) : (rev ? SF_PIN_REV_L : SF_PIN_FWD_L));
        bu_pin(PSTR("en"), SF_PIN_EN);
#endif
        bu_pin(PSTR("pwm_pin"), m ? SF_PIN_PWM_R : SF_PIN_PWM_L);
        sf_uart_puts_P(PSTR(" -- only these wheels must turn, this way\n"));
    } else {
        sf_uart_puts_P(PSTR(" sonars: cover the left module, then the right; the covered one reads short"));
        bu_pin(PSTR("trig_l"), SF_PIN_TRIG_L);
        bu_pin(PSTR("echo_l"), SF_PIN_ECHO_L);
        bu_pin(PSTR("trig_r"), SF_PIN_TRIG_R);
        bu_pin(PSTR("echo_r"), SF_PIN_ECHO_R);
        sf_uart_putc('\n');
        for (uint8_t m = 0; m < 2u; m++) {
            s_bu_count[m][0] = s_bu_count[m][1] = s_bu_count[m][2] = 0;
            s_bu_min[m] = 0xFFFFu;
            s_bu_max[m] = 0;
        }
    }
}

static void bu_sonar_line(void)
{
    sf_uart_puts_P(PSTR("W sonar"));
    for (uint8_t m = 0; m < 2u; m++) {
        bu_side(m);
        sf_uart_putc('=');
        uint8_t st = (uint8_t)s_read[m].status;
        s_bu_count[m][st]++;
        if (st == SF_SONAR_OK) {
            sf_uart_int((int32_t)s_read[m].ticks * SF_ECHO_TICK_US * 10 / 58); /* mm, at 58 us/cm */
            sf_uart_puts_P(PSTR("mm"));
            if (s_read[m].ticks < s_bu_min[m]) {
                s_bu_min[m] = s_read[m].ticks;
            }
            if (s_read[m].ticks > s_bu_max[m]) {
                s_bu_max[m] = s_read[m].ticks;
            }
        } else {
            sf_uart_puts_P(st == SF_SONAR_NO_ECHO ? PSTR("no-echo") : PSTR("SILENT"));
        }
    }
    sf_uart_putc('\n');
}

/* one verdict per module: silent at any time = wiring fault; never an echo = nothing seen */
static void bu_verdict(void)
{
    for (uint8_t m = 0; m < 2u; m++) {
        sf_uart_puts_P(PSTR("W verdict sonar"));
        bu_side(m);
        sf_uart_puts_P(PSTR(" ok="));
        sf_uart_int(s_bu_count[m][SF_SONAR_OK]);
        sf_uart_puts_P(PSTR(" no_echo="));
        sf_uart_int(s_bu_count[m][SF_SONAR_NO_ECHO]);
        sf_uart_puts_P(PSTR(" silent="));
        sf_uart_int(s_bu_count[m][SF_SONAR_SILENT]);
        if (s_bu_count[m][SF_SONAR_OK]) {
            sf_uart_puts_P(PSTR(" min_ticks="));
            sf_uart_int(s_bu_min[m]);
            sf_uart_puts_P(PSTR(" max_ticks="));
            sf_uart_int(s_bu_max[m]);
        }
        if (s_bu_count[m][SF_SONAR_SILENT]) {
            sf_uart_puts_P(PSTR(" FAIL(silent: check VCC, GND, trig and echo pins)\n"));
        } else if (!s_bu_count[m][SF_SONAR_OK]) {
            sf_uart_puts_P(PSTR(" FAIL(no echo at all: nothing in range, or trig/echo swapped with the other module)\n"));
        } else {
            sf_uart_puts_P(PSTR(" ok\n"));
        }
    }
}

void sf_app_period(void)
{
    sleep_until(s_next_us);
    wdt_reset();
    if (s_bu_n == 0u) {
        bu_start_step();
    }
    int16_t l = 0, r = 0;
    if (s_bu_step < 4u) {
        int16_t v = (s_bu_step & 1u) ? -SF_BRINGUP_PWM : SF_BRINGUP_PWM;
        if (s_bu_step >> 1) {
            r = v;
        } else {
            l = v;
        }
    }
    sf_motor_set(l, r);
    s_read[0] = sf_sonar_measure(0);
    sleep_until(s_next_us + SF_SECOND_SONAR_MS * 1000UL);
    s_read[1] = sf_sonar_measure(1);
    s_bu_n++;
    if (s_bu_step == 4u) {
        bu_sonar_line();
        if (s_bu_n == SF_BRINGUP_SONAR_PERIODS) {
            bu_verdict();
        }
    }
    if (s_bu_n == (s_bu_step < 4u ? SF_BRINGUP_STEP_PERIODS : SF_BRINGUP_SONAR_PERIODS)) {
        s_bu_n = 0;
        s_bu_step = (uint8_t)(s_bu_step == 4u ? 0u : s_bu_step + 1u);
    }
    s_seq++;
    s_next_us += SF_CONTROL_PERIOD_MS * 1000UL;
}
#else
void sf_app_period(void)
{
    sleep_until(s_next_us);
#ifdef SF_TEST_HANG_AT_PERIOD
    if (s_seq == SF_TEST_HANG_AT_PERIOD) { /* fault injection for the watchdog test */
        for (;;) {
        }
    }
#endif
#ifdef SF_TEST_STACK_BYTES
    { /* fault injection for the stack-depth test: this many bytes more stack, written once */
        volatile uint8_t deep[SF_TEST_STACK_BYTES];
        for (uint16_t i = 0; i < sizeof deep; i++) {
            deep[i] = (uint8_t)i;
        }
    }
#endif
    wdt_reset();
    sf_motor_set(s_pwm[0], s_pwm[1]); /* the action of the readings of the last period */
    s_read[0] = sf_sonar_measure(0);
    sleep_until(s_next_us + SF_SECOND_SONAR_MS * 1000UL);
    s_read[1] = sf_sonar_measure(1);
    control();
    telemetry(); /* this period's readings and the command they gave (applied next period) */
    s_seq++;
    s_next_us += SF_CONTROL_PERIOD_MS * 1000UL;
}
#endif /* SF_BRINGUP */
