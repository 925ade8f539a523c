"""Tests of the thesis text's claims about the fuzzy controller, on constructed results."""

from __future__ import annotations

from eha_sim.campaign.fidelity import QUOTES, UNTHRESHOLDED_KEY, claim_checks, claims_summary


def _entry(error: float, settle: float | None = None, settle_std: float = 0.1,
           overshoot: float | None = None, overshoot_std: float = 0.001,
           unsettled: int = 0, runs: int = 10) -> dict:
    entry: dict = {'runs': runs, 'error_nm': [error, 1.0]}
    if settle is not None:
        entry['settle_s'] = [settle, settle_std]
        if unsettled:
            entry['non_finite'] = {'settle_s': unsettled}
            entry['settle_s_counting_unsettled'] = (
                settle * (runs - unsettled) + 10.0 * unsettled) / runs
    if overshoot is not None:
        entry['overshoot_pct'] = [overshoot, overshoot_std]
    return entry


def _table_6_1(fuzzy: dict) -> dict:
    # The thesis's SGC and PC means of Table 6.1.
    return {'tables': {'6.1': {
        'fuzzy': fuzzy,
        'switched': _entry(133, 3.26, 0.76, 0.0176, 0.00652),
        'proportional': _entry(400, 3.4, 0.969, -0.00265, 0.00315)}}}


def _by_claim(results: dict) -> dict:
    return {c.claim: c for c in claim_checks(results)}


def test_a_fuzzy_controller_better_in_every_respect_keeps_every_table_6_1_claim() -> None:
    checks = _by_claim(_table_6_1(_entry(40, 2.0, 0.2, 0.005, 0.001)))
    assert set(checks) == {'best', 'faster 6.1 mean', 'faster 6.1 spread',
                           'overshoot_6.1 overshoot', 'overshoot_6.1 spread'}
    assert all(c.kept for c in checks.values())
    assert checks['best'].other == 133  # the lower of SGC and PC
    assert checks['best'].quote == QUOTES['best']
    assert claims_summary(list(checks.values())).endswith('5/5 kept')


def test_each_broken_respect_breaks_its_claim_alone() -> None:
    # Worse error than the SGC (a tie counts against it), slower, larger overshoot.
    checks = _by_claim(_table_6_1(_entry(133, 3.5, 0.2, 0.02, 0.001)))
    assert not checks['best'].kept
    assert not checks['faster 6.1 mean'].kept
    assert checks['faster 6.1 spread'].kept
    assert not checks['overshoot_6.1 overshoot'].kept
    assert checks['overshoot_6.1 spread'].kept
    assert claims_summary(list(checks.values())).endswith('2/5 kept')


def test_unsettled_runs_count_against_settling_and_its_consistency() -> None:
    # Mean of the settled runs is short, but 9 of 10 never settle (counted at 10 s).
    checks = _by_claim(_table_6_1(_entry(40, 1.0, 0.01, 0.005, 0.001, unsettled=9)))
    assert checks['faster 6.1 mean'].fuzzy == 9.1
    assert not checks['faster 6.1 mean'].kept
    assert not checks['faster 6.1 spread'].kept


def test_overshoot_claims_of_6_2_and_6_3_compare_with_the_sgc_only() -> None:
    results = {'tables': {
        '6.2': {'fuzzy': _entry(50, 3.0, overshoot=0.002),
                'switched': _entry(216, 4.07, overshoot=0.0033),
                'proportional': _entry(367, 3.14, overshoot=-0.0005)},
        '6.3': {'fuzzy': _entry(50, 3.0, overshoot=2.0),
                'switched': _entry(83.3, 2.68, overshoot=1.75)}}}
    checks = _by_claim(results)
    # |0.002| < |0.0033| although the PC's undershoot is smaller still.
    assert checks['overshoot_6.2 overshoot'].kept
    assert not checks['superior_6.3 overshoot'].kept
    assert not checks['superior_6.3 settling'].kept
    assert 'best' in checks  # 6.2 has all three controllers; 6.3 lacks the PC: no 'best'
    assert sum(c.claim == 'best' for c in claim_checks(results)) == 1


def test_sine_tables_compare_errors_in_micrometres() -> None:
    results = {'tables': {'6.7': {'fuzzy': {'error_um': [2.0, 0.1]},
                                  'switched': {'error_um': [1.5, 0.1]},
                                  'proportional': {'error_um': [3.0, 0.1]}}}}
    (check,) = claim_checks(results)
    assert (check.claim, check.fuzzy, check.other, check.kept) == ('best', 2000, 1500, False)


def test_too_slow_without_the_threshold_needs_twice_the_error_and_one_increment_more() -> None:
    def too_slow(on: float, off: float) -> bool:
        results = {'tables': {'6.4': {'fuzzy': _entry(on), UNTHRESHOLDED_KEY: _entry(off)}}}
        (check,) = claim_checks(results)
        assert check.claim == 'too_slow'
        return check.kept

    assert too_slow(40, 480)
    assert not too_slow(40, 79)   # not twice
    assert not too_slow(10, 55)   # twice, but within one increment
    assert too_slow(0, 50)
    assert not too_slow(100, 60)  # faster without it


def test_no_fuzzy_runs_no_claims() -> None:
    results = {'tables': {'6.1': {'switched': _entry(133, 3.26, overshoot=0.0176),
                                  'proportional': _entry(400, 3.4, overshoot=-0.00265)}}}
    assert claim_checks(results) == []
