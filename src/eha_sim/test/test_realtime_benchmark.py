"""Tests of the real-time benchmark's figures (eha_sim.realtime_benchmark), not of timing.

The references are schedules built by hand, whose statistics are known by construction,
and the kernel's own accounting (/proc) for the CPU and process figures.
"""

import os
import subprocess
import sys
import time

import numpy as np

from eha_common.testing import domain_id
from eha_sim.realtime_benchmark import (
    PeriodStatistics,
    all_cpu_seconds,
    child_processes,
    cpu_seconds,
    first_use_latencies,
    measure_transport_floor,
    missed_samples,
    others_cpu_seconds,
    scheduling_of,
)

MS = 1_000_000


def test_period_statistics_of_a_schedule_with_two_percent_late_ticks():
    # 980 periods of exactly 1 ms, 20 of 2.5 ms (a late tick each).
    periods = np.array([MS] * 980 + [2_500_000] * 20)
    stats = PeriodStatistics.of(np.random.default_rng(1).permutation(periods))
    assert stats.count == 1000
    assert stats.p50 == 1000.0
    assert stats.max == 2500.0
    assert stats.jitter_p99 == 1500.0  # more than 1 % deviate by 1.5 ms
    assert (stats.over_1500us, stats.over_2000us) == (20, 20)


def test_period_statistics_count_only_periods_beyond_the_limits():
    stats = PeriodStatistics.of(np.array([1_500_000, 1_500_001, 2_000_000, 2_000_001]))
    assert (stats.over_1500us, stats.over_2000us) == (3, 1)


def test_no_periods_give_nan_figures_and_zero_counts():
    stats = PeriodStatistics.of(np.array([]))
    assert stats.count == 0
    assert np.isnan(stats.jitter_p99)
    assert stats.over_1500us == 0


def test_latency_is_taken_at_the_first_tick_that_used_a_sample():
    # Samples every 1 ms; ticks 0.3 ms after them; the sample at 2 ms arrives late and the
    # tick at 2.3 ms still uses the one at 1 ms, the tick at 3.3 ms the one at 3 ms.
    ticks = np.array([300_000, 1_300_000, 2_300_000, 3_300_000, 4_300_000])
    used = np.array([0, 1 * MS, 1 * MS, 3 * MS, 4 * MS])
    samples, latencies = first_use_latencies(ticks, used)
    assert samples.tolist() == [1 * MS, 3 * MS, 4 * MS]
    assert latencies.tolist() == [300_000, 300_000, 300_000]
    assert missed_samples([1 * MS, 2 * MS, 3 * MS, 4 * MS], used.tolist()) == 1


def test_cpu_seconds_follow_the_process_work():
    before, snapshot = cpu_seconds(os.getpid()), all_cpu_seconds()
    deadline = time.process_time() + 0.2
    while time.process_time() < deadline:
        pass
    worked = cpu_seconds(os.getpid()) - before
    # utime and stime are each whole clock ticks (10 ms), each read twice: up to 4 ticks off.
    assert worked >= 0.15
    later = all_cpu_seconds()
    # Our own work counts only when we are not among "ours".
    assert others_cpu_seconds(snapshot, later, ()) >= worked - 0.02
    assert others_cpu_seconds(snapshot, later, (os.getpid(),)) < others_cpu_seconds(
        snapshot, later, ())
    assert np.isnan(cpu_seconds(2**22 + 1))  # above pid_max's default: no such process


def test_child_processes_are_found_by_node_name():
    child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)',
                              '--ros-args', '-r', '__node:=probe'])
    try:
        deadline = time.monotonic() + 10.0
        while 'probe' not in child_processes(os.getpid()) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert child_processes(os.getpid())['probe'] == child.pid
        assert scheduling_of(child.pid) == 'OTHER'
    finally:
        child.kill()
        child.wait()


def test_transport_floor_measures_every_message_of_the_pair(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id()))
    floor = measure_transport_floor(1.0)
    assert floor is not None
    assert 1000 <= floor.count <= 3100  # 1 kHz for 1 s plus up to 2 s of discovery
    # The middleware receives a message before the subscriber's thread has it, and both
    # after it was stamped.
    assert 0 < floor.reception_p50 <= floor.to_thread_p50 <= floor.to_thread_p99
    assert floor.reception_p50 <= floor.reception_p99
    assert floor.to_thread_p99 <= floor.to_thread_max
