"""Tests of the encoder's sampling policy against the register emulator (no rclpy).

References: the 50 nm scale and 32-bit counter of thesis section 3.2 / appendix A, and the
rod speed at full pump flow (4000 rpm x D_p / A, Table 2.1), about 0.14 m/s.
"""

import errno
import math

import pytest

from eha_encoder.isc3n import ISC3NDriver, ISC3NEmulator
from eha_encoder.sampler import EncoderSampler, Level

RESOLUTION = 50e-9
MODULUS = 2**32
PUMP_LIMITED_SPEED = 4000 * 2 * math.pi / 60 * 1.6925e-7 / 5.05e-4  # [m/s]
MAX_SPEED = 2 * PUMP_LIMITED_SPEED
MS = 1_000_000  # [ns]
STALE = 5e-3  # [s]


def make(simulated=True, stale_timeout=STALE):
    emulator = ISC3NEmulator(0x300)
    driver = ISC3NDriver(emulator, 0x300, 0, metres_per_count=RESOLUTION)
    driver.start()
    return emulator, EncoderSampler(driver, MAX_SPEED, stale_timeout, simulated=simulated)


def arrive(emulator, sampler, count, stamp_ns, received_ns):
    emulator.set_count(0, count % MODULUS)
    sampler.count_arrived(stamp_ns, received_ns)


def test_nothing_before_the_first_count_then_positions_across_the_wrap():
    emulator, sampler = make()
    assert sampler.sample(0) is None
    assert sampler.problems(0) == [(Level.WARN, 'waiting for simulator counts')]
    assert sampler.total_counters.published == 0
    positions = [-3_000 + 1_000 * k for k in range(6)]  # crosses the counter's 2^32 -> 0
    for k, position in enumerate(positions):
        arrive(emulator, sampler, position, k * MS, k * MS)
        sample = sampler.sample(k * MS)
        assert sample.position == pytest.approx(position * RESOLUTION, abs=1e-15)
        assert sample.raw_count == position % MODULUS
    assert sampler.total_counters.published == len(positions)
    assert sampler.problems(len(positions) * MS) == []


def test_a_stale_count_is_skipped_until_counts_resume():
    emulator, sampler = make()
    arrive(emulator, sampler, 1_000, 0, 0)
    assert sampler.sample(4 * MS) is not None  # 4 ms old: within 5 ms
    assert sampler.sample(6 * MS) is None  # 6 ms old: stale
    assert sampler.sample(7 * MS) is None
    assert sampler.total_counters.stale_samples == 2
    level, message = sampler.problems(7 * MS)[0]
    assert level == Level.ERROR
    assert 'stale' in message
    arrive(emulator, sampler, 1_010, 10 * MS, 10 * MS)
    assert sampler.sample(10 * MS).raw_count == 1_010
    # Fresh again: the period's skipped samples still warn, and so does the 6 ms gap.
    assert [level for level, _ in sampler.problems(10 * MS)] == [Level.WARN, Level.WARN]


def test_an_implausible_jump_costs_one_sample_and_is_judged_against_after():
    emulator, sampler = make()
    arrive(emulator, sampler, 0, 0, 0)
    assert sampler.sample(0) is not None
    # 0.5 m/s for 1 ms: beyond what the pump can drive the load at.
    jump = round(0.5e-3 / RESOLUTION)
    arrive(emulator, sampler, jump, 1 * MS, 1 * MS)
    assert sampler.sample(1 * MS) is None
    assert sampler.sample(1 * MS).raw_count == jump  # the counter stays: accepted now
    # 0.1 m/s for 1 ms is within reach.
    step = round(0.1e-3 / RESOLUTION)
    arrive(emulator, sampler, jump + step, 2 * MS, 2 * MS)
    assert sampler.sample(2 * MS).position == pytest.approx((jump + step) * RESOLUTION)
    # A count stamped before the previous one cannot have moved the load.
    arrive(emulator, sampler, jump + 2 * step, 1 * MS, 3 * MS)
    assert sampler.sample(3 * MS) is None
    total = sampler.total_counters
    assert (total.implausible_jumps, total.published) == (2, 3)
    assert total.largest_jump == pytest.approx(jump * RESOLUTION)
    level, message = sampler.problems(3 * MS)[0]
    assert level == Level.ERROR
    assert message.startswith('2 implausible jumps')


def test_the_limit_is_the_speed_times_the_interval_plus_one_count():
    emulator, sampler = make()
    arrive(emulator, sampler, 0, 0, 0)
    sampler.sample(0)
    limit_counts = MAX_SPEED * 1e-3 / RESOLUTION + 1  # 0.28 mm in 1 ms, plus one count
    arrive(emulator, sampler, math.floor(limit_counts), 1 * MS, 1 * MS)
    assert sampler.sample(1 * MS) is not None
    arrive(emulator, sampler, 2 * math.floor(limit_counts) + 2, 2 * MS, 2 * MS)
    assert sampler.sample(2 * MS) is None


def test_failed_reads_are_withheld_and_reported():
    emulator, sampler = make(simulated=False)

    def fail(address, value):
        raise OSError(errno.EIO, 'injected I/O error')

    emulator.on_access = fail
    assert sampler.sample(0) is None
    assert sampler.sample(1 * MS) is None
    assert sampler.total_counters.read_failures == 2
    assert 'injected I/O error' in sampler.total_counters.last_failure
    level, message = sampler.problems(1 * MS)[0]
    assert (level, message.split(',')[0]) == (Level.ERROR, '2 read failures')
    emulator.on_access = None
    emulator.set_count(0, 77)
    assert sampler.sample(2 * MS).raw_count == 77  # the card's own counter: never stale


def test_a_new_period_starts_its_counters_afresh_and_keeps_the_totals():
    emulator, sampler = make(simulated=False)
    sampler.start_period(0)
    for k in range(10):
        emulator.set_count(0, k)
        assert sampler.sample(k * MS) is not None
    assert sampler.publish_rate(10 * MS) == pytest.approx(1000.0)
    assert sampler.period_counters.max_interval == pytest.approx(1e-3)
    sampler.start_period(10 * MS)
    assert sampler.period_counters.published == 0
    assert sampler.total_counters.published == 10
    assert sampler.problems(10 * MS) == []


def test_a_count_taken_late_is_timed_by_its_stamp_not_by_the_read():
    # The encoder held up 46 ms: its first sample after reads the count it had, the next
    # the plant's newest, 0.6 mm on (the 2 mm, 1 Hz sine moves 13 mm/s). Timed by the
    # reads, 1 ms apart, that would be a 0.6 m/s jump; timed by the counts' stamps it is
    # the motion it was.
    emulator, sampler = make(stale_timeout=0.1)
    arrive(emulator, sampler, 0, 0, 0)
    first = sampler.sample(46 * MS)
    arrive(emulator, sampler, 12_000, 46 * MS, 47 * MS)  # 12000 counts of 50 nm: 0.6 mm
    second = sampler.sample(47 * MS)
    assert (first.count_stamp_ns, second.count_stamp_ns) == (0, 46 * MS)
    assert second.position - first.position == pytest.approx(0.6e-3)
    speed = (second.position - first.position) / ((second.count_stamp_ns - 0) * 1e-9)
    assert speed < MAX_SPEED < (second.position - first.position) / 1e-3


def test_a_read_of_the_card_is_its_own_sample_time():
    emulator, sampler = make(simulated=False)
    emulator.set_count(0, 5)
    assert sampler.sample(3 * MS).count_stamp_ns is None
