"""Tests of the thesis text's claims about the fuzzy controller, on constructed results."""

from __future__ import annotations

from dataclasses import replace

from eha_sim.campaign.fidelity import (
    QUOTES,
    TOO_SLOW_TABLES,
    UNTHRESHOLDED_KEY,
    claim_checks,
    claim_jobs,
    claims_summary,
    unevaluated_claims,
)
from eha_sim.campaign.scenarios import THESIS_TABLES, load_scenarios, variant_name
from eha_sim.plant.model import PlantParameters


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


def test_claims_whose_runs_were_not_selected_are_named_with_the_runs_missing() -> None:
    # Table 6.4 with the fuzzy controller alone; Table 6.1 without its unthresholded runs.
    results = {'tables': {'6.4': {'fuzzy': _entry(40)}, **_table_6_1(_entry(40, 2.0))['tables']}}
    assert unevaluated_claims(results) == [
        'too_slow (6.1): no fuzzy without the 1 rpm threshold runs',
        'best (6.4): no switched-gain, proportional runs',
        'too_slow (6.4): no fuzzy without the 1 rpm threshold runs']
    results['tables']['6.4'][UNTHRESHOLDED_KEY] = _entry(500)
    assert 'too_slow' in {c.claim for c in claim_checks(results)}
    assert len(unevaluated_claims(results)) == 2
    # No fuzzy run at all: every claim of the table is named, none is checked.
    pc_only = {'tables': {'6.7': {'proportional': {'error_um': [97.0, 0.5]}}}}
    assert claim_checks(pc_only) == []
    assert unevaluated_claims(pc_only) == ['best (6.7): no fuzzy, switched-gain runs']


def test_every_claim_of_the_thesis_tables_is_evaluable_from_the_scenarios_runs() -> None:
    # The thesis matrix runs, per table, every controller key a claim needs there: the
    # unthresholded fuzzy controller on the "too slow" tables by its controller_variants.
    scenarios = load_scenarios()
    keys: dict[str, set[str]] = {}
    for scenario in scenarios.values():
        if scenario.table in THESIS_TABLES:
            names = {variant_name(c, p) for c, p in scenario.runs()}
            keys.setdefault(scenario.table, set()).update(
                {'switched_gain': 'switched'}.get(n, n) for n in names)
    entry = _entry(40, 2.0, overshoot=0.001)
    results = {'tables': {t: dict.fromkeys(k, entry) for t, k in keys.items()}}
    assert set(results['tables']) == set(THESIS_TABLES)
    assert unevaluated_claims(results) == []
    assert {c.table for c in claim_checks(results) if c.claim == 'too_slow'} == set(
        TOO_SLOW_TABLES)
    assert len(claim_checks(results)) == 23


def test_the_claims_fuzzy_runs_are_the_fuzzy_variants_of_the_table_scenarios() -> None:
    scenarios = load_scenarios()
    params = PlantParameters()
    jobs = claim_jobs(params, [5, 6], scenarios)
    unthresholded = {(s.table, seed) for s, c, p, seed, _ in jobs
                     if p == {'motor_speed_threshold': 0.0}}
    assert unthresholded == {(t, seed) for t in TOO_SLOW_TABLES for seed in (5, 6)}
    assert {c for _, c, _, _, _ in jobs} == {'fuzzy'}
    assert len(jobs) == 2 * (len(THESIS_TABLES) + len(TOO_SLOW_TABLES))
    # A scenario file without the variant gives the fuzzy runs alone.
    plain = {'step_10um': replace(scenarios['step_10um'], controller_variants={})}
    assert [(c, p) for _, c, p, _, _ in claim_jobs(params, [1], plain)] == [('fuzzy', {})]
