"""Benchmark of ISC3N position reads through the register emulator.

Times ``ISC3NDriver.read_position`` (nine emulated port accesses per read) on a load
moving at constant speed, then the encoder node's whole sample step (``backend:=sim``,
no sampling thread: sampler, EncoderReading, publish to a subscriber in the same process)
on a topic of its own, ``/eha/benchmark/encoder/reading``. The last line is machine-readable.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time

from eha_common.topics import READING_TOPIC, SENSOR_DATA_QOS
from eha_msgs.msg import EncoderCount, EncoderReading

from .encoder_node import EncoderNode
from .isc3n import COUNTER_MASK, DEFAULT_METRES_PER_COUNT, ISC3NDriver, ISC3NEmulator

if TYPE_CHECKING:
    from collections.abc import Sequence

BENCHMARK_TOPIC = '/eha/benchmark/encoder/reading'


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


def _check_samples(samples: int) -> None:
    if samples < 1:
        msg = f'samples must be at least 1, got {samples!r}'
        raise ValueError(msg)


def _check_final_position(position: float, expected: float) -> None:
    if abs(position - expected) > DEFAULT_METRES_PER_COUNT:
        msg = f'final position {position!r} m differs from the emulated {expected!r} m'
        raise RuntimeError(msg)


def run(samples: int, speed: float = 0.1, sample_period: float = 1e-3) -> Timing:
    """Time samples reads of the driver.

    Args:
        samples: Number of reads.
        speed: Load speed in m/s; the count advances by speed times
            sample_period between reads (outside the timed region).
        sample_period: Control period in seconds (the thesis's 1 ms).

    Returns:
        Timing of one read.

    """
    _check_samples(samples)
    emulator = ISC3NEmulator()
    driver = ISC3NDriver(emulator)
    driver.start()
    counts_per_sample = round(speed * sample_period / DEFAULT_METRES_PER_COUNT)
    read_ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(samples):
        emulator.advance(0, counts_per_sample)
        t0 = clock()
        position = driver.read_position()
        read_ns[i] = clock() - t0
    _check_final_position(position, samples * counts_per_sample * DEFAULT_METRES_PER_COUNT)
    return Timing.from_ns(read_ns)


def run_node(samples: int, speed: float = 0.1, sample_period: float = 1e-3) -> Timing:
    """Time samples calls of ``EncoderNode.sample``, each publishing one reading.

    The simulator's count, stamped sample_period apart, is handed to the node
    before each sample (outside the timed region); a subscriber in the same
    context is matched to the reading publisher.

    Args:
        samples: Number of samples.
        speed: Load speed in m/s.
        sample_period: Control period in seconds.

    Returns:
        Timing of one read-and-publish sample.

    """
    _check_samples(samples)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = listener = None
    try:
        node = EncoderNode(
            context=context,
            cli_args=['--ros-args', '-r', f'{READING_TOPIC}:={BENCHMARK_TOPIC}'],
            use_global_arguments=False,
            # No sampling thread beside the timed calls: the timer fires only when spun.
            parameter_overrides=[Parameter('backend', value='sim'),
                                 Parameter('scheduler', value='timer')],
        )
        listener = rclpy.create_node('encoder_benchmark_listener', context=context)
        listener.create_subscription(EncoderReading, BENCHMARK_TOPIC, lambda _: None,
                                     SENSOR_DATA_QOS)
        deadline = time.monotonic() + 5.0
        while node.count_subscribers(BENCHMARK_TOPIC) < 1:
            if time.monotonic() > deadline:
                msg = f'no subscriber matched {BENCHMARK_TOPIC} within 5 s'
                raise RuntimeError(msg)
            time.sleep(0.01)
        counts_per_sample = round(speed * sample_period / DEFAULT_METRES_PER_COUNT)
        count = EncoderCount()
        sample_ns = np.empty(samples, dtype=np.int64)
        clock = time.perf_counter_ns
        for i in range(samples):
            count.header.stamp = Time(nanoseconds=round(i * sample_period * 1e9)).to_msg()
            count.count = i * counts_per_sample & COUNTER_MASK
            node.receive_count(count)
            t0 = clock()
            reading = node.sample()
            sample_ns[i] = clock() - t0
            if reading is None:
                msg = f'sample {i} was withheld: {node.diagnostic_status().message}'
                raise RuntimeError(msg)
        expected = (samples - 1) * counts_per_sample * DEFAULT_METRES_PER_COUNT
        _check_final_position(reading.position, expected)
        return Timing.from_ns(sample_ns)
    finally:
        for created in (listener, node):
            if created is not None:
                created.destroy_node()
        rclpy.try_shutdown(context=context)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000, help='number of driver reads')
    parser.add_argument(
        '--node-samples', type=int, default=20_000, help='number of node read-and-publish samples'
    )
    parser.add_argument('--speed', type=float, default=0.1, help='load speed in m/s')
    args = parser.parse_args(argv)
    timings = {
        'read': run(args.samples, speed=args.speed),
        'read_publish': run_node(args.node_samples, speed=args.speed),
    }
    print(
        f'samples={args.samples} node_samples={args.node_samples} speed={args.speed} m/s '
        'backend=ISC3NEmulator'
    )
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
