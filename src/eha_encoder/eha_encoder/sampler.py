"""The encoder's sampling policy: which reads of the ISC3N counter become readings.

:class:`EncoderSampler` reads the card through an :class:`~eha_encoder.isc3n.ISC3NDriver`,
withholds failed reads, implausible jumps and (simulator counts) stale data, counts what it
withheld and says what ``/diagnostics`` should report. The encoder node publishes what it
accepts; the module does not import rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

from .isc3n import COUNTER_MASK, ISC3NReadError, is_implausible_jump

if TYPE_CHECKING:
    from .isc3n import ISC3NDriver


class Level(IntEnum):
    """Severity of a diagnostics problem, with the values of ``DiagnosticStatus``."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass
class SampleCounters:
    """What happened to the samples of one diagnostics period (or since start).

    Attributes:
        published: Samples accepted as readings.
        read_failures: Reads that raised ISC3NReadError.
        implausible_jumps: Samples withheld as faster than the actuator moves.
        stale_samples: Samples skipped because the simulator's count was stale.
        last_failure: Message of the latest read failure.
        largest_jump: Largest withheld jump [m].
        max_interval: Longest time between two accepted samples [s].

    """

    published: int = 0
    read_failures: int = 0
    implausible_jumps: int = 0
    stale_samples: int = 0
    last_failure: str = ''
    largest_jump: float = 0.0
    max_interval: float = 0.0


class Sample(NamedTuple):
    """An accepted sample: the unwrapped position and the card's 32-bit counter."""

    position: float
    """Load position [m]."""
    position_counts: int
    """Signed, unwrapped position [counts]."""
    raw_count: int
    """The counter as the card holds it (32 bits)."""
    count_stamp_ns: int | None = None
    """With simulator counts: the stamp of the count read [ns, the plant's clock], when the
    plant sampled this position; None on the card, whose read is the sample."""


class EncoderSampler:
    """Turns reads of the ISC3N counter into samples, withholding those not backed by data.

    A sample is accepted only when a successful read of fresh data backs it:

    - a failed read (ISC3NReadError) is counted and withheld;
    - a sample that moved farther than ``max_plausible_speed`` allows since the previous
      read is counted as an implausible jump and withheld; the next sample is judged
      against it, so a lasting step of the counter costs one sample and a single corrupted
      read two;
    - with counts from the simulator (``simulated``), nothing is accepted before the first
      count arrives, nor while the newest is older than ``stale_timeout``; the count's
      stamp, not the read, times the sample.

    Accepted samples further apart than ``stale_timeout`` are reported as late.

    Attributes:
        driver: The started ISC3N driver that reads the counter.
        max_plausible_speed: Load speed beyond which a change of position is a fault [m/s].
        stale_timeout: Age beyond which a simulator count is stale, and gap between
            accepted samples beyond which they are late [s].
        simulated: The counter follows simulator counts (:meth:`count_arrived`).
        period_counters: Counters of the current diagnostics period.
        total_counters: Counters since start.

    """

    def __init__(self, driver: ISC3NDriver, max_plausible_speed: float, stale_timeout: float,
                 *, simulated: bool = False) -> None:
        """Sample through ``driver`` (see the attributes)."""
        self.driver = driver
        self.max_plausible_speed = max_plausible_speed
        self.stale_timeout = stale_timeout
        self.simulated = simulated
        self._stale_timeout_ns = round(stale_timeout * 1e9)
        self._metres_per_count = driver.parameters.metres_per_count
        self.period_counters = SampleCounters()
        self.total_counters = SampleCounters()
        self._previous: tuple[int, int] | None = None
        self._count_received_ns: int | None = None
        self._count_stamp_ns = 0
        self._last_accepted_ns: int | None = None
        self._period_start_ns = 0

    def count_arrived(self, stamp_ns: int, received_ns: int) -> None:
        """Note a simulator count stamped ``stamp_ns``, set into the counter at ``received_ns``."""
        self._count_received_ns = received_ns
        self._count_stamp_ns = stamp_ns

    def sample(self, now_ns: int) -> Sample | None:
        """Read the counter at ``now_ns`` [ns, monotonic]; return the sample, None if withheld."""
        if self.simulated:
            if self._count_received_ns is None:
                return None
            if now_ns - self._count_received_ns > self._stale_timeout_ns:
                self._count('stale_samples')
                return None
            sample_time_ns = self._count_stamp_ns
        else:
            sample_time_ns = now_ns
        try:
            position_counts = self.driver.read_position_counts()
        except ISC3NReadError as exc:
            self._count('read_failures')
            self.period_counters.last_failure = self.total_counters.last_failure = str(exc)
            return None
        previous, self._previous = self._previous, (sample_time_ns, position_counts)
        metres_per_count = self._metres_per_count
        position = position_counts * metres_per_count
        if previous is not None and position_counts != previous[1]:
            dt = (sample_time_ns - previous[0]) * 1e-9
            previous_position = previous[1] * metres_per_count
            if dt <= 0.0 or is_implausible_jump(
                previous_position, position, dt, self.max_plausible_speed, metres_per_count
            ):
                self._count('implausible_jumps')
                jump = abs(position - previous_position)
                for counters in (self.period_counters, self.total_counters):
                    counters.largest_jump = max(counters.largest_jump, jump)
                return None
        if self._last_accepted_ns is not None:
            interval = (now_ns - self._last_accepted_ns) * 1e-9
            for counters in (self.period_counters, self.total_counters):
                counters.max_interval = max(counters.max_interval, interval)
        self._last_accepted_ns = now_ns
        self._count('published')
        return Sample(position, position_counts, position_counts & COUNTER_MASK,
                      self._count_stamp_ns if self.simulated else None)

    def _count(self, name: str) -> None:
        for counters in (self.period_counters, self.total_counters):
            setattr(counters, name, getattr(counters, name) + 1)

    def start_period(self, now_ns: int) -> None:
        """Start a new diagnostics period at ``now_ns``."""
        self.period_counters = SampleCounters()
        self._period_start_ns = now_ns

    def publish_rate(self, now_ns: int) -> float:
        """Return the samples accepted per second over the current period [Hz]."""
        elapsed = max((now_ns - self._period_start_ns) * 1e-9, 1e-9)
        return self.period_counters.published / elapsed

    def problems(self, now_ns: int) -> list[tuple[Level, str]]:
        """Return what is wrong in the current period, each with its severity."""
        period = self.period_counters
        problems: list[tuple[Level, str]] = []
        stale_timeout = self.stale_timeout
        if self.simulated:
            if self._count_received_ns is None:
                problems.append((Level.WARN, 'waiting for simulator counts'))
            elif (age := (now_ns - self._count_received_ns) * 1e-9) > stale_timeout:
                problems.append((Level.ERROR, (
                    f'simulator counts stale: none for {age * 1e3:.1f} ms '
                    f'(stale_timeout {stale_timeout * 1e3:g} ms), not publishing')))
            elif period.stale_samples:
                problems.append((Level.WARN, (
                    f'{period.stale_samples} samples skipped on stale simulator counts')))
        if period.read_failures:
            problems.append((Level.ERROR, (
                f'{period.read_failures} read failures, not published; last: '
                f'{period.last_failure}')))
        if period.implausible_jumps:
            problems.append((Level.ERROR, (
                f'{period.implausible_jumps} implausible jumps (up to '
                f'{period.largest_jump:.3g} m, faster than {self.max_plausible_speed:.3g} m/s), '
                'not published')))
        if period.max_interval > stale_timeout:
            problems.append((Level.WARN, (
                f'readings late: up to {period.max_interval * 1e3:.1f} ms apart')))
        return problems


__all__ = ['EncoderSampler', 'Level', 'Sample', 'SampleCounters']
