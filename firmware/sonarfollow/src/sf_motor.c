#include "sf_motor.h"

#include <Arduino.h>
#include <avr/io.h>

#include "sf_config.h"

static uint8_t magnitude(int16_t v)
{
    if (v < 0) {
        v = (int16_t)-v;
    }
    return (uint8_t)(v > SF_PWM_MAX ? SF_PWM_MAX : v);
}

#if SF_DRIVE == SF_DRIVE_DIR_PWM
#if SF_PWM_TIMER != 2 || SF_PWM_CAP_TOP != SF_PWM_MAX
#error "the DIR+PWM driver code runs Timer2 with the command as compare value"
#endif

void sf_motor_init(void)
{
    SF_PWM_REG_L = 0;
    SF_PWM_REG_R = 0;
    pinMode(SF_PIN_PWM_L, OUTPUT);
    pinMode(SF_PIN_PWM_R, OUTPUT);
    pinMode(SF_PIN_DIR_L, OUTPUT);
    pinMode(SF_PIN_DIR_R, OUTPUT);
    /* phase-correct PWM, non-inverting on OC2A and OC2B, clk/64: 490 Hz (Arduino's setting) */
    TCCR2A = (uint8_t)((1u << COM2A1) | (1u << COM2B1) | (1u << WGM20));
    TCCR2B = (uint8_t)(1u << CS22);
}

void sf_motor_set(int16_t left, int16_t right)
{
    digitalWrite(SF_PIN_DIR_L, ((left < 0) ^ SF_MOTOR_INVERT_L) ? HIGH : LOW);
    digitalWrite(SF_PIN_DIR_R, ((right < 0) ^ SF_MOTOR_INVERT_R) ? HIGH : LOW);
    SF_PWM_REG_L = magnitude(left);
    SF_PWM_REG_R = magnitude(right);
}

#elif SF_DRIVE == SF_DRIVE_FWD_REV_EN
#if SF_PWM_TIMER != 1
#error "the forward/reverse/enable driver code runs Timer1"
#endif

void sf_motor_init(void)
{
    /* everything off first: enable low (all MOSFETs off), no direction, zero duty */
    pinMode(SF_PIN_EN, OUTPUT);
    digitalWrite(SF_PIN_EN, LOW);
    pinMode(SF_PIN_FWD_L, OUTPUT);
    pinMode(SF_PIN_REV_L, OUTPUT);
    pinMode(SF_PIN_FWD_R, OUTPUT);
    pinMode(SF_PIN_REV_R, OUTPUT);
    digitalWrite(SF_PIN_FWD_L, LOW);
    digitalWrite(SF_PIN_REV_L, LOW);
    digitalWrite(SF_PIN_FWD_R, LOW);
    digitalWrite(SF_PIN_REV_R, LOW);
    /* mode 8, phase-and-frequency-correct PWM with TOP = ICR1, clk/1 (Seeed's seeed_pwm):
     * f = F_CPU / (2 TOP); non-inverting on OC1A (D9) and OC1B (D10) */
    TCCR1B = 0;
    TCCR1A = (uint8_t)((1u << COM1A1) | (1u << COM1B1));
    ICR1 = SF_PWM_TOP;
    SF_PWM_REG_L = 0;
    SF_PWM_REG_R = 0;
    TCNT1 = 0;
    pinMode(SF_PIN_PWM_L, OUTPUT);
    pinMode(SF_PIN_PWM_R, OUTPUT);
    TCCR1B = (uint8_t)((1u << WGM13) | (1u << CS10));
}

/* 0..255 to 0..SF_PWM_CAP_TOP, rounded (contract/board.py Board.compare_value) */
static uint16_t compare_value(uint8_t mag)
{
    return (uint16_t)(((uint32_t)mag * SF_PWM_CAP_TOP + SF_PWM_MAX / 2) / SF_PWM_MAX);
}

/* One side: the direction pin that is to go low goes low first, so fwd and rev are never
 * high together; a zero command leaves both low (Seeed's setStop). */
static void side(uint8_t fwd, uint8_t rev, int16_t v, uint8_t invert, volatile uint16_t *ocr)
{
    uint8_t mag = magnitude(v);
    uint8_t reverse = (uint8_t)((v < 0) ^ invert);
    *ocr = compare_value(mag);
    if (mag == 0u) {
        digitalWrite(fwd, LOW);
        digitalWrite(rev, LOW);
    } else if (reverse) {
        digitalWrite(fwd, LOW);
        digitalWrite(rev, HIGH);
    } else {
        digitalWrite(rev, LOW);
        digitalWrite(fwd, HIGH);
    }
}

void sf_motor_set(int16_t left, int16_t right)
{
    side(SF_PIN_FWD_L, SF_PIN_REV_L, left, SF_MOTOR_INVERT_L, &SF_PWM_REG_L);
    side(SF_PIN_FWD_R, SF_PIN_REV_R, right, SF_MOTOR_INVERT_R, &SF_PWM_REG_R);
    /* the bridge is enabled only while a side drives (Seeed's ALLMOSON on every run) */
    digitalWrite(SF_PIN_EN, (magnitude(left) | magnitude(right)) ? HIGH : LOW);
}

#else
#error "unknown SF_DRIVE (see sonarfollow/contract/board.py DRIVES)"
#endif
