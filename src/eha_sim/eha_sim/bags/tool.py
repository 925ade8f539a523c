"""``eha_bag``: inspect, recover, export and plot EHA experiment bags.

Commands:
  eha_bag info BAG                       topics, counts, duration, run metadata
  eha_bag recover BAG                    make a killed recording a complete bag again
  eha_bag export BAG --topic T --csv OUT one CSV row per message, one column per flat field
  eha_bag plot BAG --out PNG             position, reference, error and Kp against time
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from datetime import UTC, datetime
from operator import attrgetter
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rosbags.highlevel import AnyReaderError
from rosbags.typesys.base import Nodetype

from eha_common.topics import READING_TOPIC, REFERENCE_TOPIC, STATE_TOPIC

from .store import (
    BagError,
    bag_summary,
    leaf_fields,
    open_bag,
    recover_bag,
    topic_arrays,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .store import BagSummary

_INDENT = ' ' * 19


def _stamp(ns: int | None) -> str:
    if ns is None:
        return 'none'
    utc = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
    return f'{utc:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns / 1e9:.9f})'


def _size(size: int) -> str:
    if size < 1024:
        return f'{size} B'
    exponent = min(int(math.log(size, 1024)), 3)
    return f'{size / 1024**exponent:.1f} {("KiB", "MiB", "GiB")[exponent - 1]}'


def format_summary(summary: BagSummary) -> str:
    """Render a bag summary in the layout of ``ros2 bag info``."""
    lines = []
    if summary.in_use:
        lines.append(
            'State:             RECORDING (its recorder holds the MCAP file); counts of '
            'complete chunks so far; metadata.yaml is written when the recorder stops'
        )
    elif not summary.complete:
        lines.append(
            f'State:             INCOMPLETE (no metadata.yaml: recorder killed); counts of '
            f'complete chunks only; fix with: eha_bag recover {summary.path}'
        )
    duration = 0 if summary.start_ns is None else summary.end_ns - summary.start_ns
    lines += [
        f'Files:             {", ".join(summary.files)}',
        f'Bag size:          {_size(summary.size_bytes)}',
        'Storage id:        mcap',
        f'ROS Distro:        {summary.ros_distro or "unknown"}',
        f'Duration:          {duration / 1e9:.9f}s',
        f'Start:             {_stamp(summary.start_ns)}',
        f'End:               {_stamp(summary.end_ns)}',
        f'Messages:          {summary.message_count}',
    ]
    topics = [
        f'Topic: {x.name} | Type: {x.msgtype} | Count: {x.message_count} | '
        f'Serialization Format: {x.serialization_format}'
        for x in summary.topics
    ]
    lines.append('Topic information: ' + f'\n{_INDENT}'.join(topics or ['none']))
    metadata = [f'{key}: {value}' for key, value in sorted(summary.metadata.items())]
    lines.append('Run metadata:      ' + f'\n{_INDENT}'.join(metadata or ['none']))
    return '\n'.join(lines)


def _info(args: argparse.Namespace) -> int:
    print(format_summary(bag_summary(args.bag)))
    return 0


def _recover(args: argparse.Namespace) -> int:
    report = recover_bag(args.bag)
    print(f'recovered {report.path}: {report.message_count} messages kept, '
          f'{report.bytes_discarded} bytes of an unfinished chunk discarded')
    for topic, count in sorted(report.message_counts.items()):
        print(f'  {topic}: {count}')
    print(f'last message kept at {_stamp(report.end_time_ns)}')
    return 0


def export_csv(bag: Path | str, topic: str, out: Path | str) -> tuple[int, list[str]]:
    """Write one row per message of ``topic`` with its flat fields; return rows and skips.

    Columns are ``log_time_ns`` and every field outside arrays and sequences (dotted path);
    the skipped array/sequence fields are returned.
    """
    with open_bag(bag) as reader:
        connections = [x for x in reader.connections if x.topic == topic]
        if not connections:
            msg = f'--topic: {topic} not in the bag (topics: {", ".join(sorted(reader.topics))})'
            raise ValueError(msg)
        msgtype = connections[0].msgtype
        names = [name for name, _ in leaf_fields(reader.typestore, msgtype)]
        skipped = [
            name for name, (nodetype, _) in reader.typestore.fielddefs[msgtype][1]
            if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE)
        ]
        getters = [attrgetter(name) for name in names]
        rows = 0
        with Path(out).open('w', newline='', encoding='utf8') as stream:
            writer = csv.writer(stream)
            writer.writerow(['log_time_ns', *names])
            for connection, timestamp, data in reader.messages(connections):
                message = reader.deserialize(data, connection.msgtype)
                writer.writerow([timestamp, *(get(message) for get in getters)])
                rows += 1
    return rows, skipped


def _export(args: argparse.Namespace) -> int:
    rows, skipped = export_csv(args.bag, args.topic, args.csv)
    print(f'{args.csv}: {rows} rows')
    if skipped:
        print(f'not exported (arrays/sequences): {", ".join(skipped)}', file=sys.stderr)
    return 0


def plot_bag(bag: Path | str, out: Path | str) -> list[str]:
    """Plot position/reference, error and Kp against time into an image; return panel titles.

    Uses /eha/controller/state; without it, position from /eha/encoder/reading and the
    reference from /eha/reference.
    """
    from matplotlib.figure import Figure

    summary = bag_summary(bag)
    topics = {x.name for x in summary.topics if x.message_count}
    start = summary.start_ns or 0
    panels: list[tuple[str, str, list[tuple[np.ndarray, np.ndarray, str]]]] = []
    if STATE_TOPIC in topics:
        fields = ['position', 'reference', 'error', 'gain']
        t, v = topic_arrays(bag, STATE_TOPIC, fields)
        t = (t - start) * 1e-9
        panels.append(('position and reference', 'position [µm]', [
            (t, v['reference'] * 1e6, 'reference'), (t, v['position'] * 1e6, 'position')]))
        panels.append(('error', 'error [µm]', [(t, v['error'] * 1e6, 'reference - position')]))
        panels.append(('proportional gain', 'Kp [V/m]', [(t, v['gain'], 'Kp')]))
    else:
        curves = []
        for topic, label in ((REFERENCE_TOPIC, 'reference'), (READING_TOPIC, 'position')):
            if topic in topics:
                t, v = topic_arrays(bag, topic, ['position'])
                curves.append(((t - start) * 1e-9, v['position'] * 1e6, label))
        if not curves:
            msg = (f'bag: no {STATE_TOPIC}, {READING_TOPIC} or {REFERENCE_TOPIC} '
                   'messages to plot')
            raise ValueError(msg)
        panels.append(('position and reference', 'position [µm]', curves))
    figure = Figure(figsize=(8, 2.6 * len(panels)), layout='constrained')
    axes = figure.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (title, ylabel, curves) in zip(axes, panels, strict=True):
        for t, y, label in curves:
            ax.plot(t, y, label=label, linewidth=0.8)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.grid(True, linewidth=0.3)
        ax.legend(loc='best', fontsize='small')
    axes[-1].set_xlabel('time since bag start [s]')
    figure.suptitle(str(Path(bag).name))
    figure.savefig(out, dpi=120)
    return [title for title, _, _ in panels]


def _plot(args: argparse.Namespace) -> int:
    titles = plot_bag(args.bag, args.out)
    print(f'{args.out}: {", ".join(titles)}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``eha_bag``; return 0, 1 when the bag cannot be used, 2 on bad arguments."""
    parser = argparse.ArgumentParser(prog='eha_bag', description=__doc__.split('\n')[0])
    commands = parser.add_subparsers(dest='command', required=True)
    info = commands.add_parser('info', help='topics, counts, duration and run metadata')
    info.set_defaults(run=_info)
    recover = commands.add_parser('recover', help='make a killed recording complete again')
    recover.set_defaults(run=_recover)
    export = commands.add_parser('export', help='write a topic as CSV (flat fields)')
    export.add_argument('--topic', required=True, help='topic to export')
    export.add_argument('--csv', required=True, type=Path, help='output CSV file')
    export.set_defaults(run=_export)
    plot = commands.add_parser('plot', help='plot position/reference/error/Kp against time')
    plot.add_argument('--out', required=True, type=Path, help='output image (PNG)')
    plot.set_defaults(run=_plot)
    for command in (info, recover, export, plot):
        command.add_argument('bag', type=Path, help='bag directory')
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ValueError as exc:
        print(f'eha_bag {args.command}: {exc}', file=sys.stderr)
        return 2
    except (BagError, AnyReaderError, OSError) as exc:
        print(f'eha_bag {args.command}: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
