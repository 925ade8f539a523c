import argparse

import pytest

from eha_sim.campaign.arguments import count, seed


def test_counts_are_integers_from_one():
    assert count('1') == 1
    assert count('100') == 100
    for text, message in (('0', 'must be at least 1, got 0'), ('-3', 'got -3'),
                          ('2.5', "must be an integer, got '2.5'"), ('', 'integer')):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            count(text)


def test_seeds_are_non_negative_integers():
    assert seed('0') == 0
    assert seed('1001') == 1001
    with pytest.raises(argparse.ArgumentTypeError, match='must be non-negative, got -1'):
        seed('-1')
    with pytest.raises(argparse.ArgumentTypeError, match='integer'):
        seed('one')
