import dataclasses
import math

import numpy as np
import pytest

from eha_amplifier.emulator import SMTBD1Emulator
from eha_amplifier.protocol import NegativeEncoding, speed_word_to_rpm, volts_to_speed_word
from eha_sim.bags.store import bag_summary, topic_arrays
from eha_sim.batch.runner import CONTROL_FIELDS, TICK, simulate, write_bag
from eha_sim.campaign.runs import plan
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import PlantParameters

SCENARIOS = load_scenarios()


def short(name, duration):
    return dataclasses.replace(SCENARIOS[name], duration=duration)


def test_the_thesis_matrix_covers_every_chapter_6_table():
    tables = sorted({s.table for s in SCENARIOS.values() if s.table},
                    key=lambda v: int(v.split('.')[1]))
    assert tables == [f'6.{i}' for i in range(1, 15)]
    for scenario in SCENARIOS.values():
        if scenario.table:
            assert {'proportional', 'switched_gain', 'fuzzy'} <= set(scenario.controllers)


def test_bad_scenarios_are_refused_with_the_reason(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('scenarios:\n  x:\n    title: t\n    controllers: [banana]\n'
                   '    start_position: 0.01\n    reference: {kind: hold}\n'
                   '    duration: 1.0\n    metrics: {kind: step}\n')
    with pytest.raises(ValueError, match="unknown controller 'banana'"):
        load_scenarios(bad)
    bad.write_text('scenarios:\n  x:\n    title: t\n    controllers: [fuzzy]\n'
                   '    start_position: 0.11\n    reference: {kind: step, amplitude: 0.05}\n'
                   '    duration: 1.0\n    metrics: {kind: step}\n')
    with pytest.raises(ValueError, match='reference'):
        load_scenarios(bad)
    with pytest.raises(ValueError, match='cannot read'):
        load_scenarios(tmp_path / 'missing.yaml')


def test_same_seed_same_run_other_seed_other_run():
    scenario = short('step_10um', 3.0)
    a = simulate(scenario, 'switched_gain', seed=4)
    b = simulate(scenario, 'switched_gain', seed=4)
    c = simulate(scenario, 'switched_gain', seed=5)
    assert np.array_equal(a.truth['position'], b.truth['position'])
    assert not np.array_equal(a.truth['position'], c.truth['position'])


@pytest.mark.parametrize(('name', 'controller', 'duration'), [
    ('step_1um', 'fuzzy', 1.5), ('paper_hammer', 'switched_gain', 2.1),
    ('sine_100um_0.2hz', 'proportional', 1.5), ('drift_analog', 'open_loop', 0.5)])
def test_running_the_plant_ahead_equals_advancing_it_tick_by_tick(
        monkeypatch, name, controller, duration):
    # The plant runs ahead while the speed demand is known; forced to one tick at a time
    # (the emulator promising nothing beyond the next write), the run must be the same.
    scenario = short(name, duration)
    ahead = simulate(scenario, controller, seed=3)
    monkeypatch.setattr(SMTBD1Emulator, 'speed_fixed_until', lambda self, t: t)
    stepped = simulate(scenario, controller, seed=3)
    for group in ('control', 'truth'):
        for column, values in getattr(ahead, group).items():
            assert np.array_equal(values, getattr(stepped, group)[column], equal_nan=True)
    assert ahead.frames == stepped.frames
    np.testing.assert_equal(ahead.link, stepped.link)


def test_proportional_step_is_the_linear_loop_at_large_scale():
    # A 1 cm step at Kp 585 (Fig. 4.1, appendix D Fig. 8): no overshoot, 10-90 % rise about
    # 0.27 s (linear model; the experiment's "0.3 s rise time").
    record = simulate(short('step_1cm', 3.0), 'proportional', seed=1)
    t, x = record.time, record.truth['position']
    rise = x - 0.01
    t10 = t[np.argmax(rise >= 0.001)]
    t90 = t[np.argmax(rise >= 0.009)]
    assert 0.2 < t90 - t10 < 0.4
    assert x.max() <= 0.02 + 1e-7
    assert abs(x[-1] - 0.02) < 5e-6


def test_the_link_carries_the_controller_demand_at_the_serial_rate():
    record = simulate(short('step_1cm', 2.0), 'proportional', seed=1)
    # 9600 baud: a 7-byte frame, 1 ms amplifier processing and the ':' prompt, polled at
    # 1 kHz, give the thesis's "approximately 90 Hz".
    assert 85 < record.link['command_rate_hz'] < 100
    frames = record.frames
    assert all(f.startswith(b'CV') and f.endswith(b'\r') and len(f) == 7 for _, f in frames)
    # The first frame after the step carries Kp * 1 cm = 5.85 V -> 2340 rpm.
    after = [int(f[2:6], 16) for t, f in frames if t >= 1.0]
    assert speed_word_to_rpm(after[0]) == pytest.approx(585 * 0.01 * 400, rel=1e-3)


@pytest.mark.parametrize('encoding', list(NegativeEncoding))
def test_each_frame_carries_the_word_of_the_controller_volts_of_its_tick(encoding):
    # The controller gives volts; the word is the amplifier's encoding of them (appendix A),
    # under the run's negative encoding. A 100 um step down makes negative demands.
    scenario = dataclasses.replace(short('step_1cm', 1.3),
                                   reference={'kind': 'step', 'amplitude': -100e-6})
    record = simulate(scenario, 'proportional', seed=1, negative_encoding=encoding)
    volts = record.control['volts']
    words = [(int(f[2:6], 16), volts[round(t / TICK) - 1]) for t, f in record.frames if t > 0]
    assert len(words) > 50
    assert all(word == volts_to_speed_word(v, encoding) for word, v in words)
    assert any(v < 0 for _, v in words)
    assert record.metadata['negative_encoding'] == encoding


def test_spring_load_holds_against_leakage_like_the_linear_prediction():
    # Appendix D Eq. 14: e = F (2 xi + L) / (2 A Dp kv Kp) under the spring's force.
    record = simulate(short('spring_step_3cm', 6.0), 'proportional', seed=1)
    p = PlantParameters.from_mapping(record.metadata['plant_parameters'])
    force = -record.truth['external_force'][-1]
    predicted = force * (2 * p.cross_port_leakage + p.leakage) / (
        2 * p.area * p.pump_displacement * p.motor_gain * 585)
    error = 0.04 - record.control['position'][-500:].mean()
    assert force == pytest.approx(9.88e3 * 0.03 - 11.4, rel=0.01)
    assert error == pytest.approx(predicted, rel=0.25)


def test_open_loop_digital_link_does_not_move_the_load():
    record = simulate(short('drift_digital', 3.0), 'open_loop', seed=1)
    assert np.ptp(record.truth['position']) < 50e-9
    assert math.isnan(record.control['reference'][0])


def test_bag_holds_the_graph_topics_and_the_run(tmp_path):
    record = simulate(short('step_1um', 1.5), 'fuzzy', seed=2)
    bag = write_bag(record, tmp_path / 'run01')
    summary = bag_summary(bag)
    counts = {topic.name: topic.message_count for topic in summary.topics}
    n = len(record.time)
    for topic in ('/eha/encoder/reading', '/eha/controller/state', '/eha/motor_command',
                  '/eha/sim/truth'):
        assert counts[topic] == n
    t_ns, cols = topic_arrays(bag, '/eha/controller/state', ['gain', 'position'])
    assert np.allclose(cols['gain'], record.control['gain'])
    assert np.allclose(cols['position'], record.control['position'])
    # The motor command carries the controller's volts and flags, as the message does.
    _, cols = topic_arrays(bag, '/eha/motor_command',
                           ['demand_volts', 'clamped', 'threshold_raised'])
    assert np.array_equal(cols['demand_volts'], record.control['volts'])
    assert np.array_equal(cols['threshold_raised'], record.control['threshold_raised'] > 0)
    assert cols['threshold_raised'].any()  # fuzzy's 1 rpm threshold near the target
    assert summary.metadata['controller'] == 'fuzzy'
    assert summary.metadata['seed'] == 2
    assert set(CONTROL_FIELDS) >= {'reference', 'gain', 'volts', 'clamped', 'threshold_raised'}


def test_plan_expands_controllers_sweeps_and_runs(tmp_path):
    tasks = plan(SCENARIOS, ['step_1cm', 'paper_nonlinear_pi'], None, 2, tmp_path)
    labels = {(t.scenario, t.controller, t.parameters) for t in tasks}
    # step_1cm: three controllers and the fuzzy one without its threshold (a variant).
    assert len(tasks) == 2 * (4 + 4)
    assert ('paper_nonlinear_pi', 'nonlinear_pi', (('ki', 1500.0),)) in labels
    assert ('step_1cm', 'fuzzy', (('motor_speed_threshold', 0.0),)) in labels
    assert len({t.bag for t in tasks}) == len(tasks)
    with pytest.raises(ValueError, match='unknown scenario'):
        plan(SCENARIOS, ['nope'], None, 1, tmp_path)
