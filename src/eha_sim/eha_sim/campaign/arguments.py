"""Value types for the eha_sim commands' arguments.

A bad value is refused by argparse itself: the command prints ``argument --runs: must be at
least 1, got 0`` with its usage and exits with status 2.
"""

from __future__ import annotations

import argparse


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
