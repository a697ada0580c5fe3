"""Board profiles of the contract: the Hercules wiring as Seeed's library drives it, the checks
that refuse a wiring the firmware cannot run, and the duty cap's exact inverse."""

import dataclasses

import pytest

from sonarfollow import contract
from sonarfollow.codegen import headers as codegen
from sonarfollow.contract import BOARDS, PWM_MAX, Pin


def test_hercules_is_wired_as_seeeds_library_drives_it():
    h = BOARDS["hercules"]
    # Hercules_dfs.h: PINM1F 4, PINM1R 5, PINM2F 7, PINM2R 8, PINCS 6; seeed_pwm: D9/D10 on Timer1
    assert [p.arduino for p in h.fwd] == [4, 7] and [p.arduino for p in h.rev] == [5, 8]
    assert h.enable == Pin(6) and [p.arduino for p in h.pwm] == [9, 10]
    assert h.pwm_registers == ("OCR1A", "OCR1B") and h.pwm_top == 800  # 16 MHz / (2 * 10 kHz)
    assert h.pwm_cap_top == 792 and h.compare_value(PWM_MAX) == 792  # 99 %
    # the sonars stay off the bridge's lines and the serial line; the echoes share PCINT2
    bridge = {4, 5, 6, 7, 8, 9, 10}
    assert not bridge & {p.arduino for p in h.trig + h.echo}
    assert {p.pcint for p in h.echo} == {2} and h.cycle_timer == 2 != h.pwm_timer


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_every_command_survives_the_compare_register(name):
    b = BOARDS[name]
    assert [b.command_of(b.compare_value(v)) for v in range(PWM_MAX + 1)] == list(range(PWM_MAX + 1))


@pytest.mark.parametrize("change, message", [
    ({"echo": (Pin(2), Pin(16))}, "different ports"),
    ({"trig": (Pin(4), Pin(15))}, "used twice"),
    ({"trig": (Pin(1), Pin(15))}, "serial line"),
    ({"pwm": (Pin(9), Pin(11))}, "not a Timer1 output"),
    ({"cycle_timer": 1}, "not the PWM timer"),
    ({"drive": "h-bridge"}, "drive"),
    ({"dir": (Pin(12), Pin(13))}, "fwd_rev_en driver"),
    ({"pwm_hz": 50_000}, "TOP 160"),
    ({"bootloader": "dfu"}, "bootloader"),
])
def test_a_wiring_the_firmware_cannot_run_is_refused(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(BOARDS["hercules"], **change).check()


def test_an_eight_bit_pwm_timer_cannot_cap_the_duty():
    with pytest.raises(ValueError, match="duty cap 100 only"):
        dataclasses.replace(BOARDS["uno"], duty_cap_pct=99).check()


def test_unknown_board_is_named():
    with pytest.raises(ValueError, match="unknown board 'mega'"):
        contract.board("mega")


def test_board_header_carries_the_driver_and_timers():
    text = codegen.render_board_header(BOARDS["hercules"], [])
    for line in ("#define SF_DRIVE SF_DRIVE_FWD_REV_EN", "#define SF_PIN_EN 6", "#define SF_PWM_CAP_TOP 792u",
                 "#define SF_PWM_REG_L OCR1A", "#define SF_ECHO_PCINT_VECT PCINT2_vect", "#define SF_CYCLE_TIMER 2"):
        assert line in text
    assert "SF_PIN_DIR_L" not in text
    assert "#define SF_DRIVE SF_DRIVE_DIR_PWM" in codegen.render_board_header(BOARDS["uno"], [])
