import json

import numpy as np
import pytest

from eha_sim.campaign import robustness
from eha_sim.campaign.robustness import (
    UNCERTAIN,
    distribution,
    draw_factors,
    main,
    perturbed,
    plan_tasks,
    summarise,
)
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import PlantParameters


def test_factors_are_uniform_within_the_spread_and_follow_the_seed():
    draws = [draw_factors(seed) for seed in range(400)]
    for name in UNCERTAIN:
        values = np.array([d[name] for d in draws])
        assert values.min() >= 0.7 and values.max() <= 1.3
        # uniform on [0.7, 1.3]: mean 1, standard deviation 0.6 / sqrt(12)
        assert values.mean() == pytest.approx(1.0, abs=0.02)
        assert values.std() == pytest.approx(0.6 / np.sqrt(12), rel=0.1)
    assert draw_factors(7) == draw_factors(7) != draw_factors(8)
    assert set(draw_factors(3, spread=0.0).values()) == {1.0}
    with pytest.raises(ValueError, match='spread'):
        draw_factors(1, spread=1.0)


def test_perturbed_scales_each_quantitys_parameters_and_nothing_else():
    base = PlantParameters()
    factors = {'friction': 1.3, 'leakage': 0.7, 'bulk_modulus': 1.1, 'transducer_noise': 0.9}
    p = perturbed(base, factors)
    assert p.static_friction == pytest.approx(1.3 * base.static_friction)
    assert p.coulomb_friction == pytest.approx(1.3 * base.coulomb_friction)
    assert p.cross_port_leakage == pytest.approx(0.7 * base.cross_port_leakage)
    assert p.leakage == pytest.approx(0.7 * base.leakage)
    assert p.bulk_modulus == pytest.approx(1.1 * base.bulk_modulus)
    assert p.pressure_noise == pytest.approx(0.9 * base.pressure_noise)
    changed = {f for f in base.to_mapping() if getattr(base, f) != getattr(p, f)}
    assert changed == {f for fields in UNCERTAIN.values() for f in fields}
    with pytest.raises(ValueError, match='unknown'):
        perturbed(base, {'mass': 1.1})


def test_distribution_of_1_to_100():
    d = distribution([*range(1, 101), float('nan')])
    # linear-interpolated 95th percentile of 1..100: 1 + 0.95 * 99
    assert d == {'n': 100, 'mean': 50.5, 'median': 50.5, 'p95': pytest.approx(95.05),
                 'max': 100.0}
    assert distribution([float('nan')]) == {'n': 0}


def test_summary_in_nanometres_per_scenario_and_controller():
    results = [{'scenario': 's', 'controller': c, 'metrics': {'error': e}}
               for c, e in (('a', 1e-7), ('a', 3e-7), ('b', 2e-6))]
    summary = summarise(results)
    assert summary['s']['a']['mean'] == pytest.approx(200.0)
    assert summary['s']['b']['max'] == pytest.approx(2000.0)


def test_the_plan_runs_every_draw_of_every_selected_pair_and_variant():
    scenarios = load_scenarios(robustness.default_scenarios_path())
    tasks = plan_tasks(scenarios, 3, 10, ['load_compensated', 'nonlinear_pi'])
    variants = sum(len(s.controller_variants.get('load_compensated', ())) for s in
                   scenarios.values())
    assert variants == 4  # the law without the sensor, on the four 280 N cases
    assert len(tasks) == 3 * (len(scenarios) + variants)  # nonlinear_pi is in none of them
    assert {t.seed for t in tasks} == {10, 11, 12}
    assert {t.controller for t in tasks} == {'load_compensated'}
    without = [t for t in tasks if t.variant != 'load_compensated']
    assert {t.variant for t in without} == {
        'load_compensated_integrator_threshold4e-05_pressure_sensorignored'}
    assert all(t.parameters == {'pressure_sensor': 'ignored', 'integrator_threshold': 40e-6}
               for t in without)
    assert all(t.parameters == {} for t in tasks if t.variant == 'load_compensated')


def test_main_writes_the_distribution(tmp_path, capsys):
    scenarios = tmp_path / 'short.yaml'
    scenarios.write_text(
        'scenarios:\n'
        '  hold:\n'
        '    title: short hold at 280 N\n'
        '    controllers: [load_compensated, switched_gain]\n'
        '    controller_variants: {load_compensated: [{pressure_sensor: ignored}]}\n'
        '    start_position: 0.04\n'
        '    load: {spring: true, spring_contact_position: 0.01}\n'
        '    reference: {kind: step, amplitude: 1.0e-6, delay: 0.1}\n'
        '    duration: 0.3\n'
        '    metrics: {kind: step, window: 0.1}\n')
    out = tmp_path / 'out'
    assert main(['--scenarios', str(scenarios), '--draws', '2', '--jobs', '1',
                 '--controller', 'load_compensated', '--out', str(out)]) == 0
    document = json.loads((out / 'robustness.json').read_text())
    assert [r['draw'] for r in document['runs']] == [0, 1, 0, 1]
    assert document['runs'][0]['factors'] == draw_factors(1)
    assert document['summary_nm']['hold']['load_compensated']['n'] == 2
    without = document['summary_nm']['hold']['load_compensated_pressure_sensorignored']
    assert without['n'] == 2
    # the variant ran its own law: without the readings its error differs
    assert without['mean'] != document['summary_nm']['hold']['load_compensated']['mean']
    assert (out / 'robustness.png').stat().st_size > 0
    assert '| hold | load_compensated | 2 |' in (out / 'robustness.md').read_text()
    assert '[   4/4]' in capsys.readouterr().out


def test_main_refuses_an_unknown_scenario(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(['--scenario', 'nope', '--out', str(tmp_path)])
    assert exc.value.code == 2
