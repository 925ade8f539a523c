"""Real-time helpers of the 1 kHz nodes: deadline loop, SCHED_FIFO, timer slack, gc.freeze.

:class:`DeadlineLoop` calls a function in a thread of its own at absolute deadlines
``k * period + phase`` of ``CLOCK_MONOTONIC``, skipping (and counting) deadlines it missed.
How the loop sleeps, schedules and shares its grid: docs/nodes.md. Linux only; no rclpy.
"""

from __future__ import annotations

import ctypes
import gc
import os
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Callable

_TIMER_ABSTIME = 1
_EINTR = 4
_PR_SET_TIMERSLACK = 29
_FIFO_MAX = 99


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True)
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                             ctypes.POINTER(_Timespec)]
_clock_nanosleep.restype = ctypes.c_int
_prctl = _libc.prctl
_prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                   ctypes.c_ulong]
_prctl.restype = ctypes.c_int


def sleep_until(deadline_ns: int) -> None:
    """Sleep until ``CLOCK_MONOTONIC`` reads ``deadline_ns``; return at once if it has passed."""
    request = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    while (error := _clock_nanosleep(time.CLOCK_MONOTONIC, _TIMER_ABSTIME, request, None)):
        if error != _EINTR:
            raise OSError(error, os.strerror(error))


def set_timer_slack(slack_ns: int) -> None:
    """Set the calling thread's timer slack [ns] (how late the kernel may end its sleeps)."""
    if _prctl(_PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) != 0:
        error = ctypes.get_errno()
        raise OSError(error, os.strerror(error))


def set_fifo(priority: int) -> str:
    """Put the calling thread in ``SCHED_FIFO`` at ``priority``; return what it got.

    Returns ``'SCHED_FIFO <priority>'``, or ``'SCHED_OTHER (<why>)'`` when not permitted.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as exc:
        return f'SCHED_OTHER (SCHED_FIFO {priority} not permitted: {exc.strerror})'
    return f'SCHED_FIFO {priority}'


def set_process_fifo(priority: int, skip: tuple[int, ...] = ()) -> str:
    """Put every thread of the process but those in ``skip`` (thread ids) in SCHED_FIFO.

    Threads they start later inherit it. Returns what :func:`set_fifo` returns.
    """
    for name in os.listdir('/proc/self/task'):
        tid = int(name)
        if tid in skip:
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError as exc:
            return f'SCHED_OTHER (SCHED_FIFO {priority} not permitted: {exc.strerror})'
        except ProcessLookupError:  # the thread ended meanwhile
            continue
    return f'SCHED_FIFO {priority}'


def freeze_gc() -> int:
    """Move every object alive into the permanent generation; return their count.

    Call it once start-up is done: later collections no longer traverse the start-up
    objects (modules, message types, the node). A full collection of those would hold the
    interpreter lock for about 10 to 20 ms (measured in the encoder and controller), so no
    collection runs first: the start-up's garbage stays, frozen.
    """
    gc.freeze()
    return gc.get_freeze_count()


@dataclass(frozen=True)
class LoopSettings:
    """Timing and scheduling of a :class:`DeadlineLoop`.

    Attributes:
        period: Time between two deadlines [s].
        phase: Offset of the deadlines in the grid of multiples of ``period`` of
            ``CLOCK_MONOTONIC`` [s], in ``[0, period)``.
        priority: SCHED_FIFO priority of the thread (1 to 99); 0 keeps SCHED_OTHER.
        cpus: CPUs the thread may run on; empty: those of the process.

    """

    period: float
    phase: float = 0.0
    priority: int = 0
    cpus: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        """Check the settings; ValueError names the bad one."""
        if not self.period > 0:
            msg = f'period: must be positive, got {self.period} s'
            raise ValueError(msg)
        if not 0 <= self.phase < self.period:
            msg = f'phase: must be in [0, period = {self.period:g} s), got {self.phase} s'
            raise ValueError(msg)
        if not 0 <= self.priority <= _FIFO_MAX:
            msg = f'priority: must be 0 (SCHED_OTHER) or 1 to 99 (SCHED_FIFO), got {self.priority}'
            raise ValueError(msg)
        allowed = os.sched_getaffinity(0)
        if not set(self.cpus) <= allowed:
            msg = (f'cpus: {sorted(set(self.cpus) - allowed)} not available to this process '
                   f'(it may use {sorted(allowed)})')
            raise ValueError(msg)


class DeadlineLoop:
    """Calls ``function`` in a thread of its own at the deadlines of ``settings``.

    Attributes:
        settings: Period, phase, priority and CPUs.
        overruns: Deadlines skipped because ``function`` still ran when they passed.
        scheduling: The thread's policy once started (see :func:`set_fifo`), empty before.
        error: The exception ``function`` raised, which ended the thread; None otherwise.
        deadline_ns: The deadline of the call in progress, or of the latest one
            [ns of CLOCK_MONOTONIC]; 0 before the first.

    """

    def __init__(self, function: Callable[[], None], settings: LoopSettings,
                 name: str = 'deadline-loop',
                 on_error: Callable[[BaseException], None] | None = None) -> None:
        """Prepare the thread; ``on_error`` gets, in the thread, what ``function`` raised."""
        self.settings = settings
        self.overruns = 0
        self.scheduling = ''
        self.error: BaseException | None = None
        self.deadline_ns = 0
        self._function = function
        self._on_error = on_error
        self._period_ns = round(settings.period * 1e9)
        self._phase_ns = round(settings.phase * 1e9)
        self._stop = threading.Event()
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def first_deadline(self, now_ns: int) -> int:
        """Return the first deadline of the grid after ``now_ns`` [ns of CLOCK_MONOTONIC]."""
        period, phase = self._period_ns, self._phase_ns
        return ((now_ns - phase) // period + 1) * period + phase

    @property
    def native_id(self) -> int | None:
        """Thread id of the loop thread (for the scheduler), None before :meth:`start`."""
        return self._thread.native_id

    def start(self) -> None:
        """Start the thread; return once it has set its scheduling."""
        self._thread.start()
        self._started.wait()

    def stop(self) -> None:
        """Stop the thread after its current call (at most one period from now) and join it."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def _setup(self) -> None:
        settings = self.settings
        if settings.cpus:
            os.sched_setaffinity(0, settings.cpus)
        self.scheduling = 'SCHED_OTHER'
        if settings.priority:
            self.scheduling = set_fifo(settings.priority)
        if not self.scheduling.startswith('SCHED_FIFO'):
            set_timer_slack(1)

    def _run(self) -> None:
        try:
            self._setup()
        finally:
            self._started.set()
        period = self._period_ns
        deadline = self.first_deadline(time.monotonic_ns())
        try:
            while not self._stop.is_set():
                sleep_until(deadline)
                if self._stop.is_set():
                    return
                self.deadline_ns = deadline
                self._function()
                now = time.monotonic_ns()
                deadline += period
                if now >= deadline:
                    skipped = (now - deadline) // period + 1
                    self.overruns += skipped
                    deadline += skipped * period
        except Exception as exc:  # noqa: BLE001 - handed to the owner, which reports it
            self.error = exc
            if self._on_error is not None:
                self._on_error(exc)


__all__ = ['DeadlineLoop', 'LoopSettings', 'freeze_gc', 'set_fifo', 'set_process_fifo',
           'set_timer_slack', 'sleep_until']
