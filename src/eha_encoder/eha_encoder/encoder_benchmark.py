"""Benchmark of ISC3N position reads through the register emulator.

Times ``ISC3NDriver.read_position`` (nine emulated port accesses per read)
while the emulated load moves at constant speed, and optionally a publish
callable that receives each position, e.g. the encoder node's publisher. The
last printed line is machine-readable.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .isc3n import DEFAULT_METRES_PER_COUNT, ISC3NDriver, ISC3NEmulator

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence


@dataclass(frozen=True)
class Timing:
    """Statistics of per-sample durations in microseconds."""

    median_us: float
    p99_us: float
    max_us: float

    @classmethod
    def from_ns(cls, durations_ns: np.ndarray) -> Timing:
        """Summarise durations given in nanoseconds."""
        median, p99 = np.percentile(durations_ns, [50, 99]) / 1e3
        return cls(float(median), float(p99), float(durations_ns.max()) / 1e3)


def run(
    samples: int,
    speed: float = 0.1,
    sample_period: float = 1e-3,
    publish: Callable[[float], None] | None = None,
) -> dict[str, Timing]:
    """Time samples reads, and publishes if publish is given.

    Args:
        samples: Number of reads.
        speed: Load speed in m/s; the count advances by speed times
            sample_period between reads (outside the timed region).
        sample_period: Control period in seconds (the thesis's 1 ms).
        publish: Called with each position in metres, timed separately.

    Returns:
        Timing of ``read`` and, with publish, of ``publish``.

    """
    if samples < 1:
        msg = f'samples must be at least 1, got {samples!r}'
        raise ValueError(msg)
    emulator = ISC3NEmulator()
    driver = ISC3NDriver(emulator)
    driver.start()
    counts_per_sample = round(speed * sample_period / DEFAULT_METRES_PER_COUNT)
    read_ns = np.empty(samples, dtype=np.int64)
    publish_ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(samples):
        emulator.advance(0, counts_per_sample)
        t0 = clock()
        position = driver.read_position()
        t1 = clock()
        read_ns[i] = t1 - t0
        if publish is not None:
            publish(position)
            publish_ns[i] = clock() - t1
    expected = samples * counts_per_sample * DEFAULT_METRES_PER_COUNT
    if abs(position - expected) > DEFAULT_METRES_PER_COUNT:
        msg = f'final position {position!r} m differs from the emulated {expected!r} m'
        raise RuntimeError(msg)
    timings = {'read': Timing.from_ns(read_ns)}
    if publish is not None:
        timings['publish'] = Timing.from_ns(publish_ns)
    return timings


def main(
    argv: Sequence[str] | None = None,
    publish: Callable[[float], None] | None = None,
) -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000, help='number of reads')
    parser.add_argument('--speed', type=float, default=0.1, help='load speed in m/s')
    args = parser.parse_args(argv)
    timings = run(args.samples, speed=args.speed, publish=publish)
    print(f'samples={args.samples} speed={args.speed} m/s backend=ISC3NEmulator')
    for name, timing in timings.items():
        print(
            f'{name}: median {timing.median_us:.2f} us, p99 {timing.p99_us:.2f} us, '
            f'max {timing.max_us:.1f} us'
        )
    print(
        ' '.join(
            f'{name}_{stat}_us={getattr(timing, stat + "_us"):.3f}'
            for name, timing in timings.items()
            for stat in ('median', 'p99')
        )
    )


if __name__ == '__main__':
    main()
