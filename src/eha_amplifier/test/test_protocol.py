import ctypes
import re
from pathlib import Path

import pytest

from eha_amplifier.protocol import (
    ANALOG_SPEED_CONTROL,
    COMMAND_FILES,
    SERIAL_SPEED_CONTROL,
    NegativeEncoding,
    SpeedWordEncoder,
    byte_time,
    clamp_volts,
    command_file_path,
    command_frame,
    command_frames,
    read_command_file,
    rpm_to_speed_word,
    sequence_frames,
    speed_frame,
    speed_word_to_rpm,
    volts_to_speed_word,
)

# Appendix B, initiate.txt as printed: three columns, read columnwise.
INITIATE_ROWS = [
    ('AD0000', 'KV', 'MS'),
    ('AD', 'IN', 'SS'),
    ('ID', 'IM', 'VL'),
    ('ME', 'TL', 'TL'),
    ('SS', 'VL', 'SS'),
    ('NP', 'RC', 'IM'),
    ('PM', 'ZN', 'IN'),
    ('CL', 'ZP', 'RC'),
    ('AF', 'ZW', 'SS'),
    ('FC', 'VE', 'SS'),
    ('BP', 'HW', 'ER'),
    ('KP', 'SS', 'SS'),
    ('KI', 'MS', 'AR'),
    ('FI', 'MA', 'SS'),
    ('KE', 'MS1', None),
]
APPENDIX_INITIATE = [row[col] for col in range(3) for row in INITIATE_ROWS if row[col]]
APPENDIX_FILES = {
    'manual': ['SS', 'MS', 'DI', 'MA', 'SS'],
    'stop': ['SS', 'AR', 'SS'],
    'automatic': ['SS', 'MS', 'AN', 'MA', 'SS'],
    'disconnect': ['MS', 'SS', 'MS0'],
    '10rpm': ['CV0052'],
    '100rpm': ['CV0333'],
    'neg100rpm': ['CVFEB1'],
    '0rpm': ['CV0000'],
}
RPM_PER_BIT = 4000 / 32767  # section 3.1: 0.122 rpm/bit


def driver_word(volts, twos=False):
    """Second implementation of SendComm with a C float from ctypes."""
    volts = max(-10.0, min(10.0, volts))
    float_val = ctypes.c_float(volts * 400 * 32767 / 4000).value
    if float_val >= 0:
        return int(float_val + 0.5)
    magnitude = int(-float_val + 0.5)
    return (-magnitude if twos else ~magnitude) & 0xFFFF


@pytest.mark.parametrize(
    ('rpm', 'frame'), [(10.0, b'CV0052\r'), (100.0, b'CV0333\r'), (0.0, b'CV0000\r')]
)
def test_appendix_b_speed_frames(rpm, frame):
    assert speed_frame(rpm_to_speed_word(rpm)) == frame
    assert speed_frame(volts_to_speed_word(rpm / 400)) == frame


def test_speed_word_matches_c_float_arithmetic_over_range():
    volts = [i * 1e-4 - 10.5 for i in range(0, 210001, 7)]
    for encoding, twos in (
        (NegativeEncoding.ONES_COMPLEMENT, False),
        (NegativeEncoding.TWOS_COMPLEMENT, True),
    ):
        got = [volts_to_speed_word(v, encoding) for v in volts]
        assert got == [driver_word(v, twos) for v in volts]


@pytest.mark.parametrize('twos', [False, True])
def test_the_speed_word_encoder_gives_the_driver_word_of_every_demand(twos):
    encoder = SpeedWordEncoder('twos_complement' if twos else 'ones_complement')
    # Repeated, alternating and signed demands: each word is that of its own demand.
    demands = [0.0, 0.25, 0.25, -0.25, 0.25, -0.0, 1e-6, -1e-6, 12.0, -12.0, -12.0, 0.0]
    assert [encoder.word(v) for v in demands] == [driver_word(v, twos) for v in demands]
    assert encoder.word(0.25) == 0x0333  # 100rpm.txt
    assert encoder.word(-0.25) == (0xFCCD if twos else 0xFCCC)
    with pytest.raises(ValueError, match='NaN'):
        encoder.word(float('nan'))
    assert encoder.word(-0.25) == (0xFCCD if twos else 0xFCCC)  # unchanged by the refusal


def test_the_speed_word_encoder_refuses_an_unknown_encoding():
    with pytest.raises(ValueError, match=r"negative_encoding must be one of \['ones_complement'"):
        SpeedWordEncoder('sign_magnitude')
    assert SpeedWordEncoder().negative_encoding is NegativeEncoding.ONES_COMPLEMENT


def test_clamp_to_ten_volts():
    assert clamp_volts(12.0) == 10.0
    assert clamp_volts(-12.0) == -10.0
    assert volts_to_speed_word(12.0) == 0x7FFF
    assert speed_word_to_rpm(volts_to_speed_word(25.0)) == pytest.approx(4000.0)
    assert volts_to_speed_word(-12.0, NegativeEncoding.TWOS_COMPLEMENT) == 0x8001
    assert volts_to_speed_word(-12.0, NegativeEncoding.ONES_COMPLEMENT) == 0x8000
    with pytest.raises(ValueError, match='NaN'):
        volts_to_speed_word(float('nan'))


def test_negative_encodings_minus_100_rpm():
    # 100 rpm is 819.175 counts -> 819 = 0x0333; ~0x0333 = 0xFCCC; -0x0333 = 0xFCCD.
    assert rpm_to_speed_word(-100.0) == 0xFCCC
    assert rpm_to_speed_word(-100.0, NegativeEncoding.TWOS_COMPLEMENT) == 0xFCCD
    assert rpm_to_speed_word(-100.0, 'twos_complement') == 0xFCCD
    with pytest.raises(ValueError, match='negative_encoding'):
        rpm_to_speed_word(-100.0, 'sign_magnitude')


@pytest.mark.parametrize('rpm', [-0.5, -1.0, -10.0, -99.9, -1234.5, -3999.0])
def test_negative_decoding_resolution(rpm):
    twos = speed_word_to_rpm(rpm_to_speed_word(rpm, NegativeEncoding.TWOS_COMPLEMENT))
    ones = speed_word_to_rpm(rpm_to_speed_word(rpm, NegativeEncoding.ONES_COMPLEMENT))
    assert abs(twos - rpm) <= RPM_PER_BIT / 2 + 1e-9
    assert ones == pytest.approx(twos - RPM_PER_BIT)


def test_tiny_negative_demand_reads_as_one_count_below_zero():
    assert volts_to_speed_word(-1e-6) == 0xFFFF
    assert speed_word_to_rpm(0xFFFF) == pytest.approx(-RPM_PER_BIT)
    assert volts_to_speed_word(-1e-6, NegativeEncoding.TWOS_COMPLEMENT) == 0x0000


def test_decoding_full_scale():
    assert speed_word_to_rpm(0x7FFF) == pytest.approx(4000.0)
    assert speed_word_to_rpm(0x8000) == pytest.approx(-4000.0 * 32768 / 32767)
    assert speed_word_to_rpm(0x0333) == pytest.approx(819 * RPM_PER_BIT)


def test_frame_format():
    pattern = re.compile(rb'CV[0-9A-F]{4}\r')
    for word in (0, 0x9, 0xA, 0xABC, 0x7FFF, 0x8000, 0xFFFF):
        frame = speed_frame(word)
        assert pattern.fullmatch(frame)
        assert int(frame[2:6], 16) == word
    assert speed_frame(0xABC) == b'CV0ABC\r'
    for bad in (-1, 0x10000, 1.0, True):
        with pytest.raises(ValueError, match='speed word'):
            speed_frame(bad)


def test_command_files_as_appendix_b():
    assert list(read_command_file('initiate')) == APPENDIX_INITIATE
    assert len(APPENDIX_INITIATE) == 44
    for name, commands in APPENDIX_FILES.items():
        assert list(read_command_file(name)) == commands
    assert set(COMMAND_FILES) == {'initiate', *APPENDIX_FILES}


def test_command_frames():
    assert command_frames('manual') == [b'SS\r', b'MS\r', b'DI\r', b'MA\r', b'SS\r']
    assert command_frames('disconnect') == [b'MS\r', b'SS\r', b'MS0\r']
    for name, rpm in (('10rpm', 10.0), ('100rpm', 100.0), ('0rpm', 0.0)):
        assert command_frames(name) == [speed_frame(rpm_to_speed_word(rpm))]


def test_neg100rpm_file_is_neither_encoding():
    (frame,) = command_frames('neg100rpm')
    assert frame == b'CVFEB1\r'
    for encoding in NegativeEncoding:
        assert frame != speed_frame(rpm_to_speed_word(-100.0, encoding))
    # 0xFEB1 = -335 counts: about -41 rpm, not -100 rpm.
    assert speed_word_to_rpm(0xFEB1) == pytest.approx(-335 * RPM_PER_BIT)


def test_sequences():
    serial = sequence_frames(SERIAL_SPEED_CONTROL)
    assert serial[0] == b'AD0000\r'
    assert serial[44:] == [b'SS\r', b'MS\r', b'DI\r', b'MA\r', b'SS\r']
    analog = sequence_frames(ANALOG_SPEED_CONTROL)
    assert analog[44:] == [b'SS\r', b'MS\r', b'AN\r', b'MA\r', b'SS\r']


def test_command_file_errors(tmp_path):
    with pytest.raises(ValueError, match='command file name'):
        command_file_path('fast')
    with pytest.raises(FileNotFoundError, match='stop.txt'):
        command_file_path('stop', tmp_path)
    (tmp_path / 'stop.txt').write_text('SS\nar\n')
    with pytest.raises(ValueError, match="'ar'"):
        read_command_file('stop', Path(tmp_path))
    with pytest.raises(ValueError, match='command'):
        command_frame('CV 0000')


def test_byte_time_8n1():
    assert byte_time(9600) == pytest.approx(1 / 960)
    with pytest.raises(ValueError, match='baudrate'):
        byte_time(0)
