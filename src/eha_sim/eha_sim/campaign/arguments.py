"""Value types for the eha_sim commands' arguments.

A bad value is refused by argparse itself: the command prints ``argument --runs: must be at
least 1, got 0`` with its usage and exits with status 2.
"""

from __future__ import annotations

import argparse
import re


def _integer(text: str, minimum: int, requirement: str) -> int:
    try:
        value = int(text)
    except ValueError:
        msg = f'must be an integer, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if value < minimum:
        msg = f'must be {requirement}, got {value}'
        raise argparse.ArgumentTypeError(msg)
    return value


def count(text: str) -> int:
    """Parse a count (runs, seeds, evaluations, processes): an integer of at least 1."""
    return _integer(text, 1, 'at least 1')


def seed(text: str) -> int:
    """Parse a random seed: a non-negative integer (numpy's SeedSequence refuses others)."""
    return _integer(text, 0, 'non-negative')


def scheduler_address(text: str) -> str:
    """Parse a Dask scheduler address: ``tcp://HOST:PORT``, the port in 1..65535."""
    match = re.fullmatch(r'tcp://([A-Za-z0-9.-]+|\[[0-9A-Fa-f:.]+\]):([0-9]{1,5})', text)
    if match is None or not 1 <= int(match.group(2)) <= 65535:
        msg = f'must be a Dask scheduler address tcp://HOST:PORT, got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    return text


def add_scheduler(parser: argparse.ArgumentParser) -> None:
    """Add ``--scheduler``; the command's ``--jobs`` must default to None (see below)."""
    parser.add_argument('--scheduler', type=scheduler_address, metavar='tcp://HOST:PORT',
                        help='run the simulations on the workers of this Dask scheduler '
                             'instead of local processes (docs/campaign.md)')


def refuse_scheduler_with_jobs(parser: argparse.ArgumentParser,
                               args: argparse.Namespace) -> None:
    """Refuse ``--scheduler`` with ``--jobs`` (argparse's usage line and exit status 2)."""
    if args.scheduler is not None and args.jobs is not None:
        parser.error('--scheduler and --jobs exclude each other: the cluster\'s workers '
                     'run the simulations')
