import math
import os
import struct

import numpy as np
import pytest

from eha_encoder.isc3n import (
    MAX_ACTUATOR_SPEED,
    DevPortIO,
    ISC3NDriver,
    ISC3NEmulator,
    ISC3NMode,
    ISC3NProtocolError,
    ISC3NReadError,
    ISC3NStartError,
    PortAccessError,
    is_implausible_jump,
)

BASE = 0x300


class Recorder:
    """Access hook that records (address, value) of every access."""

    def __init__(self):
        self.accesses = []

    def __call__(self, address, value):
        self.accesses.append((address, value))

    def writes(self):
        return [(a, v) for a, v in self.accesses if v is not None]


def started(emulator, **kwargs):
    driver = ISC3NDriver(emulator, base_address=emulator.base_address, **kwargs)
    driver.start()
    return driver


def naive_get_value(emulator, channel):
    """The appendix's diGetValue without a guard: MSW then LSW, each LSB then MSB."""
    words = []
    for select in ((0x59, 0x5B, 0x5D)[channel], (0x58, 0x5A, 0x5C)[channel]):
        emulator.write_byte(BASE + 2, select)
        words.append(emulator.read_byte(BASE) | emulator.read_byte(BASE + 1) << 8)
    return words[0] << 16 | words[1]


# Preset and start sequence


@pytest.mark.parametrize('preset', [0x12345678, 1, 100_000, 70_000, -1, -100_000, -(2**31)])
def test_start_writes_the_appendix_sequence(preset):
    recorder = Recorder()
    emulator = ISC3NEmulator(on_access=recorder)
    started(emulator, preset_counts=preset)
    b31_24, b23_16, b15_8, b7_0 = struct.pack('>i', preset)
    assert recorder.accesses == [
        (BASE + 3, 0x00),
        (BASE + 4, 0x00),
        (BASE + 5, 0x00),
        (BASE + 2, 0x59),
        (BASE + 1, b31_24),
        (BASE + 0, b23_16),
        (BASE + 2, 0x58),
        (BASE + 1, b15_8),
        (BASE + 0, b7_0),
    ]
    assert emulator.count(0) == struct.unpack('>I', struct.pack('>i', preset))[0]
    assert emulator.latch_resets == 1


@pytest.mark.parametrize('preset', [0, 12_345, 100_000, 0x7FFF_FFFF, -1, -70_000, -(2**31)])
def test_preset_reads_back_as_signed_position(preset):
    driver = started(ISC3NEmulator(), preset_counts=preset)
    assert driver.read_position_counts() == preset
    assert driver.read_position() == pytest.approx(preset * 50e-9, rel=1e-12)


def test_read_counts_follows_the_driver_access_order():
    recorder = Recorder()
    emulator = ISC3NEmulator(on_access=recorder)
    driver = started(emulator, channel=1, preset_counts=0x0A0B0C0D)
    recorder.accesses.clear()
    assert driver.read_counts() == 0x0A0B0C0D
    select_msw = [(BASE + 2, 0x5B), (BASE, None), (BASE + 1, None)]
    select_lsw = [(BASE + 2, 0x5A), (BASE, None), (BASE + 1, None)]
    assert recorder.accesses == select_msw + select_lsw + select_msw


# Modes


@pytest.mark.parametrize(
    ('mode', 'registers'),
    [
        (ISC3NMode.CONTINUOUS_COUNT, (0x00, 0x00)),
        (ISC3NMode.REFERENCE_INITIALISATION, (0x10, 0x2A)),
    ],
)
def test_mode_registers(mode, registers):
    recorder = Recorder()
    emulator = ISC3NEmulator(on_access=recorder)
    started(emulator, mode=int(mode))
    assert recorder.writes()[:2] == [(BASE + 3, registers[0]), (BASE + 4, registers[1])]
    assert emulator.mode is mode
    assert (emulator.read_byte(BASE + 3), emulator.read_byte(BASE + 4)) == registers


def test_mixed_mode_registers_are_flagged():
    emulator = ISC3NEmulator()
    emulator.write_byte(BASE + 3, 0x10)
    with pytest.raises(ISC3NProtocolError, match='no mode'):
        _ = emulator.mode


# Channels


def test_channels_are_independent():
    emulator = ISC3NEmulator(base_address=0x280)
    presets = (1000, -2000, 300_000)
    drivers = [
        ISC3NDriver(emulator, base_address=0x280, channel=channel, preset_counts=preset)
        for channel, preset in enumerate(presets)
    ]
    for driver in drivers:
        driver.start()
    assert [emulator.count(c) for c in range(3)] == [p & 0xFFFF_FFFF for p in presets]
    emulator.advance(1, 20)
    assert [d.read_position_counts() for d in drivers] == [1000, -1980, 300_000]
    emulator.advance(2, -300_001)
    assert [d.read_position_counts() for d in drivers] == [1000, -1980, -1]


# Wrap-around


def test_signed_position_below_zero():
    emulator = ISC3NEmulator()
    driver = started(emulator, preset_counts=3)
    assert driver.read_position_counts() == 3
    emulator.advance(0, -8)
    assert emulator.count(0) == 2**32 - 5
    assert driver.read_position_counts() == -5
    emulator.advance(0, 10)
    assert driver.read_position_counts() == 5


def test_position_is_continuous_across_2_31_and_2_32():
    emulator = ISC3NEmulator()
    start = 2**31 - 1000
    driver = started(emulator, preset_counts=start)
    rng = np.random.default_rng(1)
    deltas = rng.integers(-(10**8), 4 * 10**8, size=40)
    expected = start + np.cumsum(deltas, dtype=np.int64)
    assert expected.max() > 2**32 + 2**31
    positions = [driver.read_position_counts()]
    for delta in deltas:
        emulator.advance(0, int(delta))
        positions.append(driver.read_position_counts())
    assert positions == [start, *expected.tolist()]


# Torn reads


def test_carry_between_words_tears_the_naive_read_but_not_the_driver():
    def carry_on_lsw_select(emulator):
        def hook(address, value):
            if address == BASE + 2 and value == 0x58 and not fired:
                fired.append(True)
                emulator.advance(0, 1)

        fired = []
        return hook

    naive = ISC3NEmulator()
    naive.set_count(0, 0xFFFF)
    naive.on_access = carry_on_lsw_select(naive)
    assert naive_get_value(naive, 0) == 0x0000_0000

    emulator = ISC3NEmulator()
    driver = started(emulator, preset_counts=0xFFFF)
    emulator.on_access = carry_on_lsw_select(emulator)
    assert driver.read_counts() == 0x0001_0000 == emulator.count(0)


@pytest.mark.parametrize('step', [1, -1, 7, -7])
def test_count_moving_on_every_access(step):
    emulator = ISC3NEmulator()
    driver = started(emulator, preset_counts=0x0003_0000 - 20 * step)
    emulator.on_access = lambda address, value: emulator.advance(0, step)
    for _ in range(10):
        before = emulator.count(0)
        raw = driver.read_counts()
        after = emulator.count(0)
        assert min(before, after) <= raw <= max(before, after)


def test_msw_changing_on_every_attempt_fails():
    emulator = ISC3NEmulator()
    driver = started(emulator, max_read_attempts=3)

    def hook(address, value):
        if value == 0x58:
            emulator.advance(0, 65536)

    emulator.on_access = hook
    with pytest.raises(ISC3NReadError, match='MSW changed during each of 3 reads'):
        driver.read_counts()


# Failure paths


def test_dev_port_missing(tmp_path):
    with pytest.raises(PortAccessError, match='does not exist.*CONFIG_DEVPORT'):
        DevPortIO(str(tmp_path / 'port'))


def test_dev_port_permission_denied(tmp_path):
    path = tmp_path / 'port'
    path.write_bytes(bytes(16))
    path.chmod(0)
    root = os.geteuid() == 0
    if root:
        os.seteuid(65534)
    try:
        with pytest.raises(PortAccessError, match='permission denied.*CAP_SYS_RAWIO'):
            DevPortIO(str(path))
    finally:
        if root:
            os.seteuid(0)


def test_dev_port_addresses_bytes_by_file_offset(tmp_path):
    path = tmp_path / 'port'
    content = bytes((i * 7) & 0xFF for i in range(0x400))
    path.write_bytes(content)
    with DevPortIO(str(path)) as port:
        assert port.read_byte(0x301) == content[0x301]
        assert port.read_byte(0) == content[0]
        port.write_byte(0x302, 0x59)
        with pytest.raises(OSError, match='no data'):
            port.read_byte(0x400)
        with pytest.raises(ValueError, match='I/O port'):
            port.read_byte(0x10000)
        with pytest.raises(ValueError, match='byte'):
            port.write_byte(0x300, 256)
    changed = path.read_bytes()
    assert changed[0x302] == 0x59
    assert changed[:0x302] + changed[0x303:] == content[:0x302] + content[0x303:]
    with pytest.raises(ValueError, match='closed'):
        port.read_byte(0x300)


def test_driver_start_through_dev_port_file(tmp_path):
    path = tmp_path / 'port'
    path.write_bytes(bytes(0x400))
    with DevPortIO(str(path)) as port:
        ISC3NDriver(
            port, channel=2, mode=ISC3NMode.REFERENCE_INITIALISATION, preset_counts=0x11223344
        ).start()
    # Each port keeps the last byte written: LSW select, bits 15-8, bits 7-0, modes, latch.
    assert path.read_bytes()[0x300:0x306] == bytes((0x44, 0x33, 0x5C, 0x10, 0x2A, 0x00))


def test_read_failure_raises_and_keeps_history():
    emulator = ISC3NEmulator()
    driver = started(emulator, preset_counts=-10)
    assert driver.read_position_counts() == -10

    def fail(address, value):
        raise OSError(5, 'I/O error')

    emulator.on_access = fail
    with pytest.raises(ISC3NReadError, match='channel 0 failed') as info:
        driver.read_position()
    assert isinstance(info.value.__cause__, OSError)
    emulator.on_access = None
    emulator.advance(0, 25)
    assert driver.read_position_counts() == 15


def test_start_failure_raises():
    def fail(address, value):
        raise OSError(5, 'I/O error')

    driver = ISC3NDriver(ISC3NEmulator(on_access=fail))
    with pytest.raises(ISC3NStartError, match='0x0300'):
        driver.start()
    with pytest.raises(ISC3NReadError, match='before start'):
        driver.read_counts()


def test_emulator_rejects_what_the_card_cannot_make_sense_of():
    emulator = ISC3NEmulator()
    with pytest.raises(ISC3NProtocolError, match='no word selected'):
        emulator.read_byte(BASE)
    with pytest.raises(ISC3NProtocolError, match='outside the card'):
        emulator.write_byte(BASE + 6, 0)
    with pytest.raises(ISC3NProtocolError, match='outside the card'):
        emulator.read_byte(BASE - 1)
    with pytest.raises(ISC3NProtocolError, match='no select code'):
        emulator.write_byte(BASE + 2, 0x5E)
    with pytest.raises(ISC3NProtocolError, match='write-only'):
        emulator.read_byte(BASE + 2)
    with pytest.raises(ISC3NProtocolError, match='write-only'):
        emulator.read_byte(BASE + 5)
    with pytest.raises(ISC3NProtocolError, match='no value of mode register'):
        emulator.write_byte(BASE + 4, 0x10)
    emulator.write_byte(BASE + 2, 0x59)
    with pytest.raises(ISC3NProtocolError, match='before the high byte'):
        emulator.write_byte(BASE, 0x12)


# Conversion and parameters


def test_fifty_nanometres_is_twenty_counts_per_micrometre():
    emulator = ISC3NEmulator()
    driver = started(emulator)
    emulator.advance(0, 20)
    assert driver.read_position() == pytest.approx(1e-6, rel=1e-12)
    emulator.advance(0, 20 * 10_000 - 20)
    assert driver.read_position() == pytest.approx(10e-3, rel=1e-12)


def test_earlier_one_micrometre_scale():
    emulator = ISC3NEmulator()
    driver = started(emulator, metres_per_count=1 / 1e6)
    emulator.advance(0, 585)
    assert driver.read_position() == pytest.approx(585e-6, rel=1e-12)


@pytest.mark.parametrize(
    ('kwargs', 'message'),
    [
        ({'channel': 3}, 'channel must be 0, 1 or 2'),
        ({'channel': 1.0}, 'channel must be 0, 1 or 2'),
        ({'base_address': 0x80}, 'base_address must lie in'),
        ({'base_address': 0xFFFB}, 'base_address must lie in'),
        ({'metres_per_count': 0.0}, 'metres_per_count must be positive'),
        ({'metres_per_count': -50e-9}, 'metres_per_count must be positive'),
        ({'metres_per_count': math.nan}, 'metres_per_count must be positive'),
        ({'preset_counts': 2**31}, 'preset_counts must fit'),
        ({'preset_counts': -(2**31) - 1}, 'preset_counts must fit'),
        ({'mode': 2}, 'mode must be 0'),
        ({'max_read_attempts': 0}, 'max_read_attempts'),
    ],
)
def test_parameter_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ISC3NDriver(ISC3NEmulator(), **kwargs)


def test_highest_base_address_fits_the_port_space():
    emulator = ISC3NEmulator(base_address=0xFFFA)
    driver = started(emulator, preset_counts=42)
    assert driver.read_position_counts() == 42


# Plausibility


def test_max_actuator_speed_from_pump_flow():
    omega = 4000 * 2 * math.pi / 60
    assert omega == pytest.approx(418.9, abs=0.05)
    assert MAX_ACTUATOR_SPEED == pytest.approx(0.14, rel=0.01)


def test_implausible_jump():
    dt = 1e-3
    assert not is_implausible_jump(0.0, 0.0, dt)
    assert not is_implausible_jump(0.0, 50e-9, dt)
    assert not is_implausible_jump(0.02, 0.02 - 0.14 * dt, dt)
    assert not is_implausible_jump(0.0, 0.2 * dt, dt)
    assert is_implausible_jump(0.0, 0.3 * dt, dt)
    assert is_implausible_jump(0.0, -65536 * 50e-9, dt)
    assert is_implausible_jump(0.0, 0.1 * dt, dt, max_speed=0.05)
    with pytest.raises(ValueError, match='sample_period must be positive'):
        is_implausible_jump(0.0, 0.0, 0.0)


def test_undetected_bounce_is_flagged_as_implausible():
    emulator = ISC3NEmulator()
    driver = started(emulator, preset_counts=0xFFFF)
    before = driver.read_position()

    def bounce(address, value):
        if value == 0x58:
            emulator.advance(0, 1)
        elif value == 0x59 and emulator.count(0) == 0x1_0000:
            emulator.advance(0, -1)

    emulator.on_access = bounce
    after = driver.read_position()
    assert is_implausible_jump(before, after, 1e-3)
