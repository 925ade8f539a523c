"""The controller's parameter specifications and checks, against the thesis's values.

Thesis 4.1 (Kp = 585 V/m), 4.2 (switched gain +3000 V/m inside 5 um), 5.8 (the fuzzy
controller's 1 rpm motor-speed threshold), 7.1 (12 cm stroke); 1 kHz, 10 ms encoder timeout
and 100 ms gap latch.
"""

import math
from pathlib import Path

import pytest
import yaml

from eha_controller.laws import LAW_NAMES
from eha_controller.laws import parameter_specs as law_specs
from eha_controller.settings import (
    ReferenceSpec,
    Schedule,
    law_defaults_to_follow,
    make_law_from_parameters,
    parameter_specs,
)

CONFIG = Path(__file__).resolve().parents[1] / 'config/controller.yaml'


def defaults(controller='proportional', **changes):
    return {**{s.name: s.default for s in parameter_specs(controller)}, **changes}


def test_every_law_parameter_is_declared_with_the_thesis_defaults():
    specs = {s.name: s for s in parameter_specs('switched_gain')}
    assert len(specs) == len(parameter_specs('switched_gain'))  # one spec a name
    assert {s.name for law in LAW_NAMES for s in law_specs(law)} <= set(specs)
    assert specs['controller'].default == 'switched_gain'
    assert (specs['kp'].default, specs['switched_gain'].default) == (585.0, 3000.0)
    assert specs['switched_gain_threshold'].default == 5e-6
    assert specs['kp'].range == (1.0, 5000.0)
    assert 'used by proportional, switched_gain, nonlinear_pi' in specs['kp'].description
    assert (specs['stroke_min'].default, specs['stroke_max'].default) == (0.0, 0.12)
    assert specs['encoder_timeout'].default == 0.008  # eight samples at 1 kHz
    assert specs['encoder_gap_latch'].default == 0.1
    # 2 x 4000 rpm x D_p / A (thesis 3.1, nomenclature: 1.6925e-7 m^3/rad, 5.05e-4 m^2)
    top_speed = 4000 * 2 * math.pi / 60 * 1.6925e-7 / 5.05e-4
    assert specs['max_plausible_speed'].default == pytest.approx(2 * top_speed)
    assert top_speed == pytest.approx(0.140, abs=5e-4)
    assert (specs['rate'].default, specs['rate'].read_only) == (1000.0, True)
    assert specs['realtime_priority'].range == (0, 99)
    assert math.isnan(specs['reference_position'].default)
    assert 'negative_encoding' not in specs  # the amplifier's business


def test_the_motor_speed_threshold_defaults_to_1_rpm_for_fuzzy_only():
    for law in LAW_NAMES:
        (spec,) = [s for s in parameter_specs(law) if s.name == 'motor_speed_threshold']
        assert spec.default == (1.0 if law == 'fuzzy' else 0.0), law


def test_law_parameters_follow_the_controller_unless_set():
    fuzzy = defaults('fuzzy')
    assert law_defaults_to_follow('fuzzy', 'proportional', fuzzy, set()) == {
        'motor_speed_threshold': 0.0}
    assert law_defaults_to_follow('proportional', 'fuzzy', defaults(), set()) == {
        'motor_speed_threshold': 1.0}
    set_by_hand = {**fuzzy, 'motor_speed_threshold': 2.0}
    assert law_defaults_to_follow('fuzzy', 'proportional', set_by_hand, set()) == {}
    assert law_defaults_to_follow('fuzzy', 'proportional', fuzzy,
                                  {'motor_speed_threshold'}) == {}
    # Shared parameters with equal defaults (kp) never move; nor does anything for a non-law.
    assert law_defaults_to_follow('proportional', 'switched_gain', defaults(), set()) == {}
    assert law_defaults_to_follow('fuzzy', 'banana', fuzzy, set()) == {}
    assert law_defaults_to_follow('fuzzy', 'fuzzy', fuzzy, set()) == {}


def test_the_law_is_built_from_its_parameters_and_refusals_name_the_parameter():
    law = make_law_from_parameters(defaults('switched_gain'))
    assert (law.gain(4e-6), law.gain(-4e-6), law.gain(6e-6)) == (3585.0, 3585.0, 585.0)
    with pytest.raises(ValueError, match='kp \\+ switched_gain = 5500 V/m exceeds 5000 V/m'):
        make_law_from_parameters(defaults('switched_gain', kp=2500.0))
    with pytest.raises(ValueError, match="^controller: unknown control law 'banana'"):
        make_law_from_parameters(defaults(controller='banana'))
    with pytest.raises(ValueError, match='^fis_file: cannot read /no/such.fis'):
        make_law_from_parameters(defaults('fuzzy', fis_file='/no/such.fis'))
    with pytest.raises(ValueError, match='^fis_output must be one of'):
        make_law_from_parameters(defaults('fuzzy', fis_output='volts'))


def test_a_reference_is_checked_against_the_stroke_before_and_at_its_start():
    step = ReferenceSpec.from_parameters(defaults(reference='step', reference_amplitude=0.05))
    step.check()  # NaN start: starting low in the stroke fits
    assert step.start(0.05).value(1.0) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="reference 'step': start_position \\+ amplitude = 0.15"):
        step.start(0.1)
    too_far = ReferenceSpec.from_parameters(defaults(reference='step', reference_amplitude=0.13))
    with pytest.raises(ValueError, match='no start position in the stroke fits'):
        too_far.check()
    hold = ReferenceSpec.from_parameters(defaults(reference='hold'))
    assert hold.start(0.0423).value(5.0) == 0.0423  # NaN: where the load is
    topic = ReferenceSpec.from_parameters(defaults(reference='topic'))
    assert topic.start(0.06) is None
    with pytest.raises(ValueError, match=r'outside the stroke \[0, 0.12\] m'):
        topic.start(0.121)
    with pytest.raises(ValueError, match="^reference: unknown reference 'ramp'"):
        ReferenceSpec.from_parameters(defaults(reference='ramp'))


def test_the_schedule_is_1_khz_with_the_tick_after_the_sample():
    schedule = Schedule.from_parameters(defaults())
    assert (schedule.scheduler, schedule.rate, schedule.sample_wait) == (
        'realtime', 1000.0, 5e-4)
    assert (schedule.loop.period, schedule.loop.phase, schedule.loop.priority) == (
        1e-3, 3e-4, 80)
    with pytest.raises(ValueError, match='sample_wait: phase \\+ sample_wait = 0.0011 s'):
        Schedule.from_parameters(defaults(sample_wait=8e-4))
    with pytest.raises(ValueError, match="^scheduler: must be one of"):
        Schedule.from_parameters(defaults(scheduler='cron'))
    with pytest.raises(ValueError, match='^phase: '):
        Schedule.from_parameters(defaults(phase=2e-3))


def test_the_params_file_holds_the_node_defaults():
    values = yaml.safe_load(CONFIG.read_text())['controller']['ros__parameters']
    specs = {s.name: s.default for s in parameter_specs('fuzzy')}
    assert set(values) <= set(specs)
    assert {name: specs[name] for name in values} == values
