"""Tests of the deadline loop and scheduling helpers (eha_common.realtime).

References: clock_nanosleep(2) with TIMER_ABSTIME never returns before the deadline;
sched_setscheduler(2) makes the calling thread SCHED_FIFO when permitted, which
os.sched_getscheduler reports; gc.freeze moves every tracked object to the permanent
generation (gc.get_freeze_count). No timing thresholds: only orderings the kernel
guarantees.
"""

import gc
import os
import threading
import time

import pytest

from eha_common.realtime import (
    DeadlineLoop,
    LoopSettings,
    freeze_gc,
    set_fifo,
    sleep_until,
)

PERIOD_NS = 1_000_000


@pytest.mark.parametrize(('kwargs', 'name'), [
    ({'period': 0.0}, 'period'),
    ({'period': 1e-3, 'phase': 1e-3}, 'phase'),
    ({'period': 1e-3, 'phase': -1e-6}, 'phase'),
    ({'period': 1e-3, 'priority': 100}, 'priority'),
    ({'period': 1e-3, 'cpus': (os.cpu_count() + 7,)}, 'cpus'),
])
def test_bad_settings_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=f'^{name}: '):
        LoopSettings(**kwargs)


def test_sleep_until_never_returns_early():
    for offset_ns in (-5_000_000, 0, 200_000, 2_000_000):
        deadline = time.monotonic_ns() + offset_ns
        sleep_until(deadline)
        assert time.monotonic_ns() >= deadline


@pytest.mark.parametrize('phase', [0.0, 3e-4, 9.99e-4])
def test_first_deadline_is_the_next_point_of_the_grid(phase):
    loop = DeadlineLoop(lambda: None, LoopSettings(1e-3, phase))
    phase_ns = round(phase * 1e9)
    for now in (0, 1, phase_ns, phase_ns + 1, 123_456_789_012, 10**15 + phase_ns - 1):
        deadline = loop.first_deadline(now)
        assert (deadline - phase_ns) % PERIOD_NS == 0
        assert now < deadline <= now + PERIOD_NS


def test_calls_come_one_per_deadline_never_before_it():
    phase_ns = 250_000
    calls = []
    loop = DeadlineLoop(lambda: calls.append(time.monotonic_ns()),
                        LoopSettings(1e-3, phase_ns * 1e-9))
    loop.start()
    time.sleep(0.05)
    loop.stop()
    assert len(calls) > 5
    # The deadline each call belongs to: the latest grid point at or before it.
    slots = [(t - phase_ns) // PERIOD_NS for t in calls]
    assert all(b > a for a, b in zip(slots, slots[1:], strict=False))
    assert loop.error is None


def test_each_call_sees_its_own_deadline_on_the_grid():
    phase_ns = 400_000
    seen = []
    loop = DeadlineLoop(lambda: seen.append((loop.deadline_ns, time.monotonic_ns())),
                        LoopSettings(1e-3, phase_ns * 1e-9))
    assert loop.deadline_ns == 0
    loop.start()
    time.sleep(0.05)
    loop.stop()
    assert len(seen) > 5
    deadlines = [deadline for deadline, _ in seen]
    assert all((deadline - phase_ns) % PERIOD_NS == 0 for deadline in deadlines)
    assert all(b > a for a, b in zip(deadlines, deadlines[1:], strict=False))
    # Called at or after its deadline, and before the next one began.
    assert all(called >= deadline for deadline, called in seen)
    assert all(called < deadline for (_, called), (deadline, _) in zip(seen, seen[1:],
                                                                          strict=False))
    assert loop.deadline_ns == deadlines[-1]


def test_a_late_call_skips_deadlines_instead_of_bursting():
    calls = []

    def slow():
        calls.append(time.monotonic_ns())
        time.sleep(3.5e-3)

    loop = DeadlineLoop(slow, LoopSettings(1e-3))
    loop.start()
    time.sleep(0.04)
    loop.stop()
    assert len(calls) >= 3
    assert all(b - a >= 3_500_000 for a, b in zip(calls, calls[1:], strict=False))
    # Each call outlasts three deadlines at least; none of them gets a call of its own.
    assert loop.overruns >= 3 * (len(calls) - 1)


def test_an_exception_ends_the_thread_and_is_handed_over():
    failures = []
    done = threading.Event()

    def fail():
        raise RuntimeError('tick failed')

    def on_error(exc):
        failures.append(exc)
        done.set()

    loop = DeadlineLoop(fail, LoopSettings(1e-3), on_error=on_error)
    loop.start()
    assert done.wait(5.0)
    loop.stop()
    assert isinstance(loop.error, RuntimeError)
    assert failures == [loop.error]


def test_set_fifo_reports_the_policy_the_thread_has():
    result = {}

    def run():
        result['reported'] = set_fifo(10)
        result['policy'] = os.sched_getscheduler(0)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    if result['reported'].startswith('SCHED_FIFO'):
        assert result['policy'] == os.SCHED_FIFO
    else:
        assert result['reported'].startswith('SCHED_OTHER (SCHED_FIFO 10 not permitted')
        assert result['policy'] == os.SCHED_OTHER
    # The caller's own thread is untouched.
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_loop_thread_gets_the_priority_asked_for_where_permitted():
    policies = []
    loop = DeadlineLoop(lambda: policies.append(os.sched_getscheduler(0)),
                        LoopSettings(1e-3, priority=10))
    loop.start()
    time.sleep(0.01)
    loop.stop()
    expected = os.SCHED_FIFO if loop.scheduling == 'SCHED_FIFO 10' else os.SCHED_OTHER
    assert policies
    assert set(policies) == {expected}


def test_freeze_gc_moves_the_live_objects_out_of_collection():
    kept = [object() for _ in range(3)], {'a': []}
    try:
        frozen = freeze_gc()
        assert frozen == gc.get_freeze_count() > 0
        # Collections no longer see the objects alive at the freeze.
        assert not any(obj is kept for obj in gc.get_objects())
    finally:
        gc.unfreeze()
    assert any(obj is kept for obj in gc.get_objects())
