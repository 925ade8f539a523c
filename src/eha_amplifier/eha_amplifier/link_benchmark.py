"""Benchmark: SerialLink against the SMT-BD1 emulator on a pty at 9600 bit/s.

A pty has no baud-rate pacing; the emulator paces its input and replies by the
wire time itself (10 bits a byte), so the rate measured is what a 9600-baud line
allows. The demand changes at 1 kHz, as the thesis's 1 kHz control loop offers
it. Prints the achieved command rate and the command-to-wire latency; the last
line is ``command_rate_hz=.. latency_p50_ms=.. latency_p99_ms=..``.
"""

from __future__ import annotations

import argparse
import math
import time

from eha_amplifier.emulator import PtyServer, SMTBD1Config, SMTBD1Emulator
from eha_amplifier.link import LinkConfig, SerialLink
from eha_amplifier.protocol import BAUD_RATE, byte_time, rpm_to_speed_word


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=3.0, help='seconds of streaming')
    parser.add_argument(
        '--demand-rate', type=float, default=1000.0, help='demand updates per second'
    )
    parser.add_argument(
        '--processing-time', type=float, default=1e-3, help='emulator seconds per command'
    )
    args = parser.parse_args(argv)
    if not args.duration > 0:
        parser.error('--duration must be positive')
    if not args.demand_rate > 0:
        parser.error('--demand-rate must be positive')

    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=args.processing_time))
    cycle = 8 * byte_time(BAUD_RATE) + args.processing_time
    with PtyServer(emulator) as server:
        start = time.monotonic()
        with SerialLink(LinkConfig(server.path)) as link:
            init_time = time.monotonic() - start
            period = 1.0 / args.demand_rate
            begin = time.monotonic()
            k = 0
            while (now := time.monotonic()) - begin < args.duration:
                rpm = 100.0 * math.sin(2 * math.pi * (now - begin))
                link.set_demand(rpm_to_speed_word(rpm))
                k += 1
                time.sleep(max(0.0, begin + k * period - time.monotonic()))
            stats = link.stats()
        overruns = emulator.overruns
    p50_ms, p99_ms = stats.latency_p50 * 1e3, stats.latency_p99 * 1e3
    print(f'init sequence ({stats.command_frames} commands): {init_time:.3f} s')
    print(f'demands offered: {k} in {args.duration:.1f} s')
    print(f'speed frames: {stats.speed_frames}, superseded demands: {stats.superseded}')
    print(f'timeouts: {stats.timeouts}, errors: {stats.errors}, emulator overruns: {overruns}')
    print(
        f'wire limit (7-byte frame + prompt + {args.processing_time * 1e3:.1f} ms processing): '
        f'{1 / cycle:.1f} Hz'
    )
    print(f'achieved command rate: {stats.command_rate_hz:.1f} Hz')
    print(f'command-to-wire latency: p50 {p50_ms:.3f} ms, p99 {p99_ms:.3f} ms')
    print(
        f'command_rate_hz={stats.command_rate_hz:.2f} '
        f'latency_p50_ms={p50_ms:.3f} latency_p99_ms={p99_ms:.3f}'
    )


if __name__ == '__main__':
    main()
