"""Tests of the SMT-BD1 emulator: replies, prompt timing, drive modes, the pty server.

References: appendix B's command files and the 9600 bit/s 8N1 wire time (section 3.1).
"""

import time

import pytest
import serial

from eha_amplifier.emulator import (
    GARBLED_REPLY,
    REJECT_REPLY,
    AmplifierMode,
    PtyServer,
    SMTBD1Config,
    SMTBD1Emulator,
)
from eha_amplifier.protocol import PROMPT

BYTE = 10 / 9600  # 8N1: start bit, 8 data bits, stop bit at 9600 bit/s
RPM_PER_BIT = 4000 / 32767
MANUAL = b'SS\rMS\rDI\rMA\rSS\r'  # appendix B manual.txt
AUTOMATIC = b'SS\rMS\rAN\rMA\rSS\r'  # appendix B automatic.txt
STOP = b'SS\rAR\rSS\r'  # appendix B stop.txt
DISCONNECT = b'MS\rSS\rMS0\r'  # appendix B disconnect.txt


def settled(emulator, data, t=0.0):
    """Send data at t and return a time after all replies have been sent."""
    emulator.receive(data, t)
    end = t + len(data) * BYTE + 1.0
    emulator.pending_output(end)
    return end


def test_speed_frame_timing_and_prompt():
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=1e-3))
    t = settled(emulator, MANUAL)
    emulator.receive(b'CV0052\r', t)
    effect = t + 7 * BYTE + 1e-3
    assert emulator.speed_rpm(effect - 1e-6) == 0.0
    assert emulator.speed_rpm(effect) == pytest.approx(82 * RPM_PER_BIT)
    assert emulator.pending_output(effect + BYTE - 1e-6) == b''
    assert emulator.pending_output(effect + BYTE) == b':'
    assert emulator.commands[-1].text == 'CV0052'
    assert emulator.commands[-1].time == pytest.approx(t + 7 * BYTE)


def test_each_accepted_command_gets_one_prompt():
    emulator = SMTBD1Emulator()
    emulator.receive(MANUAL, 0.0)
    assert emulator.pending_output(1.0) == b':' * 5
    assert [c.text for c in emulator.commands] == ['SS', 'MS', 'DI', 'MA', 'SS']
    assert all(c.accepted for c in emulator.commands)


def test_manual_mode_follows_cv():
    emulator = SMTBD1Emulator()
    t = settled(emulator, MANUAL)
    assert emulator.mode is AmplifierMode.MANUAL
    assert emulator.enabled
    t = settled(emulator, b'CVFCCD\r', t)
    assert emulator.speed_rpm(t) == pytest.approx(-819 * RPM_PER_BIT)


def test_cv_has_no_effect_before_manual_mode():
    emulator = SMTBD1Emulator()
    emulator.receive(b'CV0333\r', 0.0)
    assert emulator.pending_output(1.0) == b':'
    assert emulator.speed_rpm(1.0) == 0.0
    assert emulator.mode is AmplifierMode.DISCONNECTED


def test_automatic_mode_follows_analog_input_not_cv():
    emulator = SMTBD1Emulator()
    t = settled(emulator, AUTOMATIC)
    assert emulator.mode is AmplifierMode.AUTOMATIC
    emulator.set_analog_input(2.5, t)
    assert emulator.speed_rpm(t) == pytest.approx(1000.0)
    t = settled(emulator, b'CV0333\r', t)
    assert emulator.speed_rpm(t) == pytest.approx(1000.0)
    emulator.set_analog_input(-12.0, t)
    assert emulator.speed_rpm(t) == pytest.approx(-4000.0)


def test_stop_and_restart():
    emulator = SMTBD1Emulator()
    t = settled(emulator, MANUAL + b'CV0333\r')
    assert emulator.speed_rpm(t) > 99.0
    t = settled(emulator, STOP, t)
    assert emulator.speed_rpm(t) == 0.0
    assert not emulator.enabled
    t = settled(emulator, b'CV0333\r', t)
    assert emulator.speed_rpm(t) == 0.0
    t = settled(emulator, MANUAL + b'CV0052\r', t)
    assert emulator.speed_rpm(t) == pytest.approx(82 * RPM_PER_BIT)


def test_disconnect():
    emulator = SMTBD1Emulator()
    t = settled(emulator, MANUAL + b'CV0333\r')
    t = settled(emulator, DISCONNECT, t)
    assert emulator.mode is AmplifierMode.DISCONNECTED
    assert emulator.speed_rpm(t) == 0.0


def test_speed_is_fixed_until_the_earliest_command_effect():
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=1e-3))
    t = settled(emulator, MANUAL)
    rpm = emulator.speed_rpm(t)
    # Nothing pending: the shortest command (AR and CR) written at t acts 3 bytes + 1 ms on.
    fixed = emulator.speed_fixed_until(t)
    assert fixed == pytest.approx(t + 3 * BYTE + 1e-3, abs=1e-12)
    emulator.receive(b'CV0333\rAR\r', t)
    assert emulator.speed_fixed_until(t) == pytest.approx(t + 7 * BYTE + 1e-3, abs=1e-12)
    assert emulator.speed_rpm(fixed - 1e-9) == rpm
    # A frame in flight: its effect bounds the time, even for a later write.
    t = settled(emulator, MANUAL, fixed)
    emulator.speed_rpm(t)
    emulator.receive(b'CV0052\r', t)
    effect = t + 7 * BYTE + 1e-3
    assert emulator.speed_fixed_until(t + 0.5) == pytest.approx(effect, abs=1e-12)
    assert emulator.speed_rpm(effect - 1e-9) == 0.0 < emulator.speed_rpm(effect)
    # A line begun needs only its CR.
    emulator.receive(b'CV0333', effect + BYTE)
    later = effect + 8 * BYTE
    assert emulator.speed_fixed_until(later) == pytest.approx(later + BYTE + 1e-3, abs=1e-12)
    # The analog input may change at any time.
    analog = SMTBD1Emulator()
    t = settled(analog, AUTOMATIC)
    assert analog.speed_fixed_until(t) == t


def test_demand_history_is_in_virtual_time():
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=0.0))
    t = settled(emulator, MANUAL)
    emulator.receive(b'CV0052\rCV0333\r', t)
    assert emulator.speed_rpm(t + 7 * BYTE) == pytest.approx(82 * RPM_PER_BIT)
    assert emulator.speed_rpm(t + 14 * BYTE) == pytest.approx(819 * RPM_PER_BIT)
    with pytest.raises(ValueError, match='time must not decrease'):
        emulator.speed_rpm(t)


@pytest.mark.parametrize(
    'line', [b'XY', b'cv0000', b'CV12', b'CV00000', b'CVGGGG', b'DI1', b'AR\xff', b'A' * 40]
)
def test_rejected_commands(line):
    emulator = SMTBD1Emulator()
    emulator.receive(line + b'\r', 0.0)
    assert emulator.pending_output(1.0) == REJECT_REPLY
    assert REJECT_REPLY == b'?\r\n:'
    assert not emulator.commands[-1].accepted


def test_crlf_and_empty_lines():
    emulator = SMTBD1Emulator()
    emulator.receive(b'SS\r\n\r', 0.0)
    assert emulator.pending_output(1.0) == b'::'
    assert [c.text for c in emulator.commands] == ['SS']


def test_full_initiate_file_is_accepted():
    initiate = (
        'AD0000 AD ID ME SS NP PM CL AF FC BP KP KI FI KE KV IN IM TL VL RC ZN ZP ZW VE HW SS '
        'MS MA MS1 MS SS VL TL SS IM IN RC SS SS ER SS AR SS'
    ).split()
    emulator = SMTBD1Emulator()
    emulator.receive(b''.join(c.encode() + b'\r' for c in initiate), 0.0)
    assert emulator.pending_output(10.0) == b':' * 44
    assert all(c.accepted for c in emulator.commands)
    assert not emulator.enabled


def test_xoff_holds_and_xon_resumes_output():
    # XOFF arrives 1 byte after the CR, before the processing time has passed.
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=5e-3))
    emulator.receive(b'SS\r\x13', 0.0)
    assert emulator.paused
    assert emulator.pending_output(1.0) == b''
    emulator.receive(b'\x11', 1.0)
    assert emulator.pending_output(1.0 + 2 * BYTE - 1e-6) == b''
    assert emulator.pending_output(1.0 + 2 * BYTE) == b':'
    assert [c.text for c in emulator.commands] == ['SS']


def test_output_is_paced_at_wire_rate():
    emulator = SMTBD1Emulator()
    emulator.inject_output(b'abc', 0.0)
    assert emulator.pending_output(2.5 * BYTE) == b'ab'
    assert emulator.next_output_time() == pytest.approx(3 * BYTE)
    assert emulator.pending_output(3 * BYTE) == b'c'
    assert emulator.next_output_time() is None


def test_input_is_paced_at_wire_rate_and_overrun_counted():
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=1e-3))
    t = settled(emulator, MANUAL)
    assert emulator.overruns == 4  # the file was sent without waiting for prompts
    emulator.receive(b'CV0052\r', t)
    assert emulator.overruns == 4
    emulator.receive(b'CV0333\r', t)  # written before the first prompt came back
    assert emulator.commands[-1].time == pytest.approx(t + 14 * BYTE)
    assert emulator.overruns == 5


def test_silent_amplifier_records_but_never_answers():
    emulator = SMTBD1Emulator()
    emulator.silent = True
    emulator.receive(b'SS\r', 0.0)
    assert emulator.pending_output(1.0) == b''
    assert emulator.received == b'SS\r'
    assert emulator.commands == []


def test_garbled_amplifier_acts_but_answers_garbage():
    emulator = SMTBD1Emulator()
    emulator.garbled = True
    emulator.receive(MANUAL + b'CV0333\r', 0.0)
    assert emulator.pending_output(1.0) == GARBLED_REPLY * 6
    assert PROMPT not in GARBLED_REPLY
    assert b'?' not in GARBLED_REPLY
    assert emulator.speed_rpm(1.0) == pytest.approx(0x333 * RPM_PER_BIT)


def test_config_errors():
    with pytest.raises(ValueError, match='baudrate'):
        SMTBD1Config(baudrate=0)
    with pytest.raises(ValueError, match='processing_time'):
        SMTBD1Config(processing_time=-1.0)


def test_pty_server_serves_pyserial():
    with PtyServer(SMTBD1Emulator()) as server:
        port = serial.Serial(server.path, 9600, xonxoff=True, timeout=1.0, exclusive=True)
        start = time.monotonic()
        port.write(b'SS\r')
        assert port.read(1) == b':'
        # The reply cannot come back before 3 bytes in, 1 ms processing and 1 byte out.
        assert time.monotonic() - start >= 4 * BYTE + 1e-3
        port.write(b'XY\r')
        assert port.read(4) == b'?\r\n:'
        port.close()
        assert [c.text for c in server.emulator.commands] == ['SS', 'XY']


def test_pty_server_close_disconnects_client():
    server = PtyServer(SMTBD1Emulator())
    port = serial.Serial(server.path, 9600, xonxoff=True, timeout=0.5)
    server.close()
    with pytest.raises(serial.SerialException):
        port.read(1)
    with pytest.raises(serial.SerialException):
        port.write(b'SS\r')
    port.close()
