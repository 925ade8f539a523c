"""Tests of the aggregation of measured runs into results.json (thesis names, discrete error)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from eha_sim.batch.runner import simulate
from eha_sim.campaign.fidelity import load_thesis_results
from eha_sim.campaign.measurement import RunMetrics, analyse_record
from eha_sim.campaign.results import results_document, table_sort_key
from eha_sim.campaign.scenarios import load_scenarios


def _run(scenario: str, table: str, controller: str, error_nm: float, seed: int) -> RunMetrics:
    return RunMetrics(bag=Path(f'bags/{scenario}/{controller}/run{seed:02d}'),
                      scenario=scenario, variant=controller, controller=controller,
                      mode='batch', seed=seed, table=table, kind='step',
                      definition={'metrics': {'kind': 'step', 'window': 2.0}},
                      values={'error_nm': error_nm})


def test_aggregation_discretises_and_maps_names() -> None:
    thesis = load_thesis_results()
    runs = [_run('step_1cm', '6.1', 'switched_gain', 90.0, 1),
            _run('step_1cm', '6.1', 'switched_gain', 176.0, 2),
            _run('spring_step_1cm', '6.9', 'proportional', 4680.0, 1)]
    tables = results_document(runs, thesis)['tables']
    switched = tables['6.1']['switched']
    assert switched['error_nm'] == pytest.approx([133.0, 86.0 / math.sqrt(2)])
    # Thesis Table 6.1: 133 +- 53.7 nm is discretised to 150 +- 50 nm.
    assert switched['discrete_nm'] == [150.0, 50.0]
    spring = tables['6.9']['proportional']
    assert spring['error_um'] == pytest.approx([4.68, 0.0])
    assert spring['discrete_um'] == pytest.approx([4.7, 0.0])
    assert list(tables) == ['6.1', '6.9']


def test_results_count_runs_that_never_settled_at_the_record_end() -> None:
    # 0.5 s after a 1 cm step the load is still microns out: neither run settles.
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    runs = [analyse_record(simulate(short, 'proportional', seed)) for seed in (1, 2)]
    entry = results_document(runs, load_thesis_results())['tables']['6.1']['proportional']
    assert entry['settle_s'] == [None, None]
    assert entry['non_finite'] == {'settle_s': 2}
    assert entry['settle_s_counting_unsettled'] == 1.5


def test_tables_sort_by_number_not_text() -> None:
    assert sorted(['6.10', '6.2', '6.1', '6.14'], key=table_sort_key) == [
        '6.1', '6.2', '6.10', '6.14']
