"""Tests of the fidelity goal: cells judged by hand-computed ratios and distances, orderings."""

from __future__ import annotations

import pytest

from eha_sim.campaign.fidelity import fidelity_cells, fidelity_summary, ordering_checks


def _results(cells: dict[str, dict[str, dict[str, list]]]) -> dict:
    return {'tables': cells}


def test_fidelity_cells_hand_computed() -> None:
    thesis = {'tables': {
        '6.1': {'proportional': {'error_nm': [400, 418], 'settle_s': [3.4, 0.969],
                                 'overshoot_pct': [-0.00265, 0.00315]},
                'switched': {'error_nm': [133, 53.7], 'settle_s': [3.26, 0.76],
                             'overshoot_pct': [1.75, 0.361]}},
        '6.3': {'proportional': {'error_nm': [50, 0]}, 'switched': {'error_nm': [83.3, 57.7]}},
        '6.6': {'proportional': {'error_nm': [30, 0]}},
        '6.8': {'units': 'um', 'proportional': {'error_um': [2.3, 0.18]}},
    }}
    ours = _results({
        '6.1': {'proportional': {'runs': 10, 'error_nm': [750, 1], 'settle_s': [None, None],
                                 'non_finite': {'settle_s': 10},
                                 'settle_s_counting_unsettled': 10.0,
                                 'overshoot_pct': [0.003, 0]},
                'switched': {'error_nm': [140, 1], 'settle_s': [1.5, 0],
                             'overshoot_pct': [4.0, 0]},
                'fuzzy': {'error_nm': [10, 1]}},
        '6.3': {'proportional': {'error_nm': [160, 1]}, 'switched': {'error_nm': [140, 1]}},
        '6.6': {'proportional': {'error_nm': [75, 1]}},
        '6.8': {'proportional': {'error_um': [1.2, 0.1]}},
    })
    cells = {(c.table, c.controller, c.metric): c for c in fidelity_cells(ours, thesis)}
    assert len(cells) == 10  # fuzzy is not part of the goal
    pc = cells['6.1', 'proportional', 'error_nm']
    assert (pc.ratio, pc.meets_goal) == (pytest.approx(1.875), True)
    # 83.3 vs 140: 56.7 nm off, but within a factor of 2 (1.68).
    sgc = cells['6.3', 'switched', 'error_nm']
    assert (sgc.ratio, sgc.meets_goal) == (pytest.approx(140 / 83.3), True)
    # 50 vs 160: 110 nm off and a factor of 3.2.
    assert not cells['6.3', 'proportional', 'error_nm'].meets_goal
    # 30 vs 75: a factor of 2.5 but only 45 nm off, and the thesis's value is under 100 nm.
    small = cells['6.6', 'proportional', 'error_nm']
    assert (small.ratio, small.meets_goal) == (pytest.approx(2.5), True)
    assert cells['6.8', 'proportional', 'error_um'].meets_goal  # ratio 0.52
    assert not cells['6.1', 'proportional', 'overshoot_pct'].meets_goal  # sign differs
    assert 'sign' in cells['6.1', 'proportional', 'overshoot_pct'].reason
    assert not cells['6.1', 'switched', 'overshoot_pct'].meets_goal  # 4.0 / 1.75 = 2.29
    assert not cells['6.1', 'switched', 'settle_s'].meets_goal  # 1.5 / 3.26 = 0.46
    unsettled = cells['6.1', 'proportional', 'settle_s']
    assert unsettled.ours == 10.0 and not unsettled.meets_goal  # 10 / 3.4 = 2.9
    assert '10 of 10 runs never settled' in unsettled.reason
    listed = fidelity_cells(ours, thesis)
    first_met = [c.meets_goal for c in listed].index(True)
    assert not any(c.meets_goal for c in listed[:first_met])
    assert all(c.meets_goal for c in listed[first_met:])
    checks = ordering_checks(ours, thesis)
    assert fidelity_summary(ours, thesis) == (
        f'fidelity: 5/10 cells meet the goal, {sum(c.kept for c in checks)}/{len(checks)} '
        'orderings kept')


def test_fidelity_counts_runs_that_never_settled_at_the_record_end() -> None:
    thesis = {'tables': {'6.3': {'proportional': {'settle_s': [2.06, 0.169]},
                                 'switched': {'settle_s': [2.68, 0.301]}}}}
    # Half the SGC runs settled at 2.5 s, half never within the 10 s record: 6.25 s at least.
    ours = _results({'6.3': {
        'proportional': {'runs': 10, 'settle_s': [2.1, 0.1]},
        'switched': {'runs': 10, 'settle_s': [2.5, 0.1], 'non_finite': {'settle_s': 5},
                     'settle_s_counting_unsettled': 6.25}}})
    cells = {(c.table, c.controller, c.metric): c for c in fidelity_cells(ours, thesis)}
    sgc = cells['6.3', 'switched', 'settle_s']
    assert (sgc.ours, sgc.meets_goal) == (6.25, False)  # the settled runs alone: 0.93
    assert '5 of 10 runs never settled' in sgc.reason
    assert cells['6.3', 'proportional', 'settle_s'].meets_goal
    (check,) = ordering_checks(ours, thesis)
    assert (check.ours_switched, check.kept) == (6.25, True)  # PC < SGC as in the thesis


def test_ordering_checks_ties_and_signs() -> None:
    thesis = {'tables': {
        '6.1': {'proportional': {'error_nm': [400, 1], 'overshoot_pct': [-0.00265, 1]},
                'switched': {'error_nm': [133, 1], 'overshoot_pct': [0.0176, 1]}},
        '6.3': {'proportional': {'error_nm': [1650, 1]}, 'switched': {'error_nm': [83.3, 1]}},
        '6.10': {'proportional': {'error_um': [18.1, 1]}, 'switched': {'error_um': [18.23, 1]}},
        '6.12': {'proportional': {'error_um': [5.58, 1]}, 'switched': {'error_um': [3.98, 1]}},
    }}
    ours = _results({
        '6.1': {'proportional': {'error_nm': [750, 1], 'overshoot_pct': [-0.01, 1]},
                'switched': {'error_nm': [140, 1], 'overshoot_pct': [0.02, 1]}},
        '6.3': {'proportional': {'error_nm': [100, 1]}, 'switched': {'error_nm': [140, 1]}},
        '6.10': {'proportional': {'error_um': [5.0, 1]}, 'switched': {'error_um': [30.0, 1]}},
        '6.12': {'proportional': {'error_um': [4.0, 1]}, 'switched': {'error_um': [4.1, 1]}},
    })
    checks = {(c.table, c.metric): c for c in ordering_checks(ours, thesis)}
    assert checks['6.1', 'error_nm'].kept
    assert checks['6.1', 'overshoot_pct'].kept  # signed: undershoot below overshoot
    assert not checks['6.3', 'error_nm'].kept  # thesis PC > SGC, ours PC < SGC
    assert checks['6.10', 'error_um'].thesis_order == '~'  # 18.1 vs 18.23: within 5 %
    assert checks['6.10', 'error_um'].kept
    assert checks['6.12', 'error_um'].ours_order == '~'  # 4.0 vs 4.1
    assert checks['6.12', 'error_um'].kept
    assert [c.table for c in ordering_checks(ours, thesis)][:2] == ['6.1', '6.1']
    assert [c.table for c in ordering_checks(ours, thesis)][-1] == '6.12'
