"""The controller's run rules: start-up, reference starts and changes, staged plans, reset.

Thesis 4.1 (Kp = 585 V/m), 4.2 (3585 V/m inside 5 um), 5.8 (1 rpm threshold at 400 rpm/V),
7.1 (12 cm stroke).
"""

import math

import pytest

from eha_controller.settings import parameter_specs
from eha_controller.supervisor import Supervisor

KP = 585.0
VOLTS_PER_RPM = 1 / 400.0


def values(controller='proportional', **changes):
    return {**{s.name: s.default for s in parameter_specs(controller)}, **changes}


def supervisor(controller='proportional', **changes):
    refusals = []
    return Supervisor(values(controller, **changes), refusals.append), refusals


def tick_at(sup, t, position):
    sup.on_reading(t, position)
    return sup.tick(t)


def test_nothing_runs_until_the_first_finite_reading_which_starts_the_hold_there():
    sup, _ = supervisor()
    assert sup.tick(0.001) is None
    assert not sup.loop.state.fault
    assert sup.on_reading(0.002, 0.0423)
    assert not sup.on_reading(0.003, 0.0423)  # started once
    s = sup.tick(0.003)
    assert (s.reference, s.volts) == (0.0423, 0.0)
    s = tick_at(sup, 0.004, 0.0423 + 2e-4)
    assert s.volts == pytest.approx(-KP * 2e-4)


def test_a_non_finite_first_reading_latches_and_cannot_be_reset():
    sup, _ = supervisor(reference_position=0.06)
    assert not sup.on_reading(0.001, math.nan)
    assert sup.loop.state.fault_reason == 'encoder reading is not finite (nan)'
    assert sup.reset_fault(0.001) == (
        False, 'fault kept (encoder reading is not finite (nan)): no finite encoder reading yet')


def test_the_laws_of_the_thesis_through_the_run():
    sup, _ = supervisor('switched_gain', reference_position=0.06)
    assert tick_at(sup, 0.001, 0.06 - 4e-6).gain == KP + 3000.0
    assert tick_at(sup, 0.002, 0.06 + 6e-6).gain == KP
    fuzzy, _ = supervisor('fuzzy', reference_position=0.06)
    s = tick_at(fuzzy, 0.001, 0.06 - 1e-6)  # asks for about 0.5 rpm: raised to 1 rpm
    assert s.threshold_raised
    assert s.volts == pytest.approx(VOLTS_PER_RPM)


def test_a_staged_change_applies_at_the_next_tick_only():
    sup, _ = supervisor(reference_position=0.06)
    assert tick_at(sup, 0.001, 0.059).volts == pytest.approx(0.585)
    sup.stage(values(reference_position=0.06, kp=700.0), {'kp'})
    assert sup.loop.law.gain(1e-3) == KP  # still running
    assert tick_at(sup, 0.002, 0.059).volts == pytest.approx(0.7)
    with pytest.raises(ValueError, match='kp \\+ switched_gain = 5500'):
        sup.stage(values('switched_gain', kp=2500.0,
                         reference_position=0.06), {'controller', 'kp'})
    assert tick_at(sup, 0.003, 0.059).volts == pytest.approx(0.7)  # the refusal changed nothing


def test_a_new_reference_starts_at_the_newest_position_at_the_tick_that_applies_it():
    sup, _ = supervisor()
    tick_at(sup, 0.001, 0.05)
    changed = values(reference='step', reference_amplitude=1e-3, reference_delay=0.5)
    sup.stage(changed, {'reference', 'reference_amplitude', 'reference_delay'})
    sup.on_reading(0.010, 0.0501)
    assert sup.tick(0.010).reference == 0.0501  # t = 0 of the step
    assert tick_at(sup, 0.509, 0.0501).reference == 0.0501
    assert tick_at(sup, 0.520, 0.0501).reference == pytest.approx(0.0511)


def test_a_stroke_change_rechecks_the_running_reference_without_restarting_it():
    sup, _ = supervisor(reference='step', reference_amplitude=1e-3, reference_delay=0.01)
    tick_at(sup, 0.001, 0.06)
    with pytest.raises(ValueError, match="reference 'step': start_position \\+ amplitude"):
        sup.stage(values(reference='step', reference_amplitude=1e-3, reference_delay=0.01,
                         stroke_max=0.0605), {'stroke_max'})
    sup.stage(values(reference='step', reference_amplitude=1e-3, reference_delay=0.01,
                     stroke_max=0.1), {'stroke_max'})
    assert tick_at(sup, 0.012, 0.06).reference == pytest.approx(0.061)  # not restarted


def test_a_reference_outside_the_stroke_at_the_first_reading_latches_until_one_fits():
    sup, refusals = supervisor(reference='step', reference_amplitude=0.05)
    s = tick_at(sup, 0.001, 0.1)  # 0.15 m is beyond the 0.12 m stroke
    assert s.fault and s.volts == 0.0
    assert 'start_position + amplitude = 0.15 m is outside the stroke' in s.fault_reason
    assert (sup.reference_refusals, refusals) == (1, [s.fault_reason])
    assert not sup.reset_fault(0.001)[0]
    wider = values(reference='step', reference_amplitude=0.05, stroke_max=0.2)
    sup.stage(wider, {'stroke_max'})
    tick_at(sup, 0.002, 0.1)
    assert sup.reset_fault(0.002)[0]
    s = tick_at(sup, 0.003, 0.1)
    assert (s.fault, s.reference) == (False, 0.1)


def test_topic_values_outside_the_stroke_are_refused_and_the_last_one_kept():
    sup, refusals = supervisor(reference='topic')
    assert tick_at(sup, 0.001, 0.06).reference == 0.06  # the position until a message
    assert sup.on_reference_value(0.061, '/eha/reference')
    for refused in (0.5, -0.01, math.nan):
        assert sup.on_reference_value(refused, '/eha/reference')
    assert sup.reference_refusals == 3
    assert refusals[0].startswith('/eha/reference: position = 0.5 m is outside the stroke')
    assert refusals[0].endswith('keeping 0.061000000 m')
    s = tick_at(sup, 0.002, 0.06)
    assert (s.reference, s.volts) == (0.061, pytest.approx(KP * 1e-3))
    hold, _ = supervisor()
    assert not hold.on_reference_value(0.061, '/eha/reference')  # not in topic mode


def test_a_fault_resets_only_on_a_fresh_finite_reading():
    sup, _ = supervisor(reference_position=0.06, encoder_timeout=0.005,
                        encoder_gap_latch=0.005)
    tick_at(sup, 0.001, 0.06)
    assert sup.reset_fault(0.001) == (True, 'no fault latched')
    s = sup.tick(0.007)  # 6 ms without a reading
    assert s.fault_reason == 'no encoder reading for 6.0 ms (encoder_gap_latch 5 ms)'
    assert sup.reset_fault(0.007) == (
        False, 'fault kept (no encoder reading for 6.0 ms (encoder_gap_latch 5 ms)): the '
        'newest encoder reading is 6.0 ms old (timeout 5 ms)')
    sup.on_reading(0.008, math.inf)
    assert 'not finite (inf)' in sup.reset_fault(0.008)[1]
    sup.on_reading(0.009, 0.059)
    assert tick_at(sup, 0.009, 0.059).fault  # latched until the reset
    assert sup.reset_fault(0.009) == (
        True, 'fault cleared (was: no encoder reading for 6.0 ms (encoder_gap_latch 5 ms))')
    assert tick_at(sup, 0.010, 0.059).volts == pytest.approx(0.585)


def test_the_watchdog_and_plausibility_parameters_are_checked_and_applied():
    sup, _ = supervisor(reference_position=0.06)
    tick_at(sup, 0.001, 0.06)
    with pytest.raises(ValueError, match=r'^encoder_gap_latch: 0.05 s must be in \[encoder_'):
        sup.stage(values(reference_position=0.06, encoder_timeout=0.08,
                         encoder_gap_latch=0.05), {'encoder_timeout'})
    sup.stage(values(reference_position=0.06, stroke_max=0.07, stroke_margin=0.001),
              {'stroke_max', 'stroke_margin'})
    assert not tick_at(sup, 0.002, 0.06).fault
    # The new stroke is the readings' too: 0.0712 m is beyond 0.07 m + 1 mm.
    sup.on_reading(0.003, 0.0712, 0.003 - 1.0)  # sampled long ago: no jump
    s = sup.tick(0.003)
    assert (s.fault, s.volts) == (True, 0.0)
    assert s.fault_reason == ('encoder reading 0.071200 m is outside the stroke [0, 0.07] m '
                              '(margin 1 mm)')
