import math
from dataclasses import fields

import control
import numpy as np
import pytest

from eha_controller.fis import config_path, load_system
from eha_controller.laws import (
    KP_MAX,
    LAW_NAMES,
    FuzzyLaw,
    FuzzyParameters,
    NonlinearPILaw,
    NonlinearPIParameters,
    ProportionalLaw,
    SwitchedGainLaw,
    apply_motor_speed_threshold,
    make_law,
    parameter_specs,
)

# Thesis 3.1: +-10 V demand, 4000 rpm maximum motor speed.
VOLTS_FULL_SCALE = 10.0
RPM_FULL_SCALE = 4000.0
ONE_RPM_VOLTS = VOLTS_FULL_SCALE / RPM_FULL_SCALE


def test_law_names():
    assert LAW_NAMES == ('proportional', 'switched_gain', 'fuzzy', 'nonlinear_pi',
                         'load_compensated')


def test_proportional_demand_and_clamp():
    law = ProportionalLaw()
    out = law.update(1e-3, 1e-3)
    assert (out.volts, out.gain, out.clamped, out.threshold_raised, out.integral) == (
        pytest.approx(0.585), 585.0, False, False, 0.0)
    # 10 V / 585 V/m = 17.09 mm: beyond it the demand saturates.
    assert law.update(0.017, 1e-3).clamped is False
    out = law.update(0.0171, 1e-3)
    assert (out.volts, out.clamped) == (VOLTS_FULL_SCALE, True)
    assert law.update(-0.05, 1e-3).volts == -VOLTS_FULL_SCALE


def test_switched_gain_switches_at_5_um():
    law = SwitchedGainLaw()
    assert law.gain(5e-6) == 585.0
    assert law.gain(-5e-6) == 585.0
    assert law.gain(4.999e-6) == 3585.0
    assert law.gain(-4.999e-6) == 3585.0
    assert law.gain(0.0) == 3585.0
    assert law.update(4e-6, 1e-3).volts == pytest.approx(3585 * 4e-6)
    assert law.update(6e-6, 1e-3).volts == pytest.approx(585 * 6e-6)


def test_fuzzy_gain_is_the_shipped_system_of_the_error_magnitude():
    law = FuzzyLaw()
    kp = load_system(config_path()).scalar()
    for e in (0.0, 1e-7, 57.4e-6, 3e-4, 2e-3, 0.1):
        assert law.gain(e) == kp(e)
        assert law.gain(-e) == kp(e)
    assert abs(law.gain(57.4e-6) - 1060) <= 10
    out = law.update(-0.05, 1e-3)
    assert (out.volts, out.clamped) == (-VOLTS_FULL_SCALE, True)


def test_fuzzy_motor_speed_threshold_is_one_rpm_with_the_error_sign():
    law = FuzzyLaw()
    # 1 um at Kp ~ 1250 V/m: 1.25 mV, i.e. 0.5 rpm, below the 1 rpm threshold.
    out = law.update(1e-6, 1e-3)
    assert out.threshold_raised
    assert out.volts == pytest.approx(ONE_RPM_VOLTS, rel=1e-12)
    out = law.update(-1e-6, 1e-3)
    assert out.volts == pytest.approx(-ONE_RPM_VOLTS, rel=1e-12)
    out = law.update(0.0, 1e-3)
    assert (out.volts, out.threshold_raised) == (0.0, False)
    # 4 um at ~1250 V/m is 5 mV = 2 rpm: untouched.
    out = law.update(4e-6, 1e-3)
    assert not out.threshold_raised
    assert out.volts == pytest.approx(law.gain(4e-6) * 4e-6)
    unthresholded = FuzzyLaw(FuzzyParameters(motor_speed_threshold=0.0))
    assert unthresholded.update(1e-6, 1e-3).volts == pytest.approx(unthresholded.gain(1e-6) * 1e-6)


def test_threshold_function_is_usable_by_any_law():
    assert apply_motor_speed_threshold(0.001, 1e-6, 1.0) == (pytest.approx(ONE_RPM_VOLTS), True)
    assert apply_motor_speed_threshold(-0.001, 0.0, 2.0) == (
        pytest.approx(-2 * ONE_RPM_VOLTS), True)
    assert apply_motor_speed_threshold(0.001, 1e-6, 0.0) == (0.001, False)
    assert apply_motor_speed_threshold(0.0, 1e-6, 1.0) == (0.0, False)
    law = make_law('proportional', motor_speed_threshold=1.0)
    out = law.update(-1e-6, 1e-3)
    assert (out.volts, out.threshold_raised) == (pytest.approx(-ONE_RPM_VOLTS), True)
    assert make_law('switched_gain').update(1e-7, 1e-3).volts == pytest.approx(3585e-7)


def test_nonlinear_pi_integrates_only_inside_threshold():
    law = NonlinearPILaw(NonlinearPIParameters(ki=500.0))
    dt = 1e-3
    for _ in range(1000):
        out = law.update(10e-6, dt)
    assert law.integral_volts == 0.0
    assert out.volts == pytest.approx(585 * 10e-6)
    for _ in range(1000):
        law.update(2e-6, dt)
    # Constant error e for t = 1 s: integral ki * e * t.
    assert law.integral_volts == pytest.approx(500 * 2e-6 * 1.0, rel=1e-9)
    held = law.integral_volts
    out = law.update(-8e-6, dt)
    assert law.integral_volts == held
    assert out.integral == held
    assert out.volts == pytest.approx(585 * -8e-6 + held)
    law.reset()
    assert law.integral_volts == 0.0


def test_nonlinear_pi_anti_windup_bounds_the_integrator():
    law = NonlinearPILaw(NonlinearPIParameters(ki=5000.0))
    e, dt = 4e-6, 1e-2
    # Unbounded, the integrator would reach 5000 * 4e-6 * 1000 s = 20 V.
    for _ in range(100000):
        out = law.update(e, dt)
        assert out.volts <= VOLTS_FULL_SCALE
    assert law.integral_volts == pytest.approx(VOLTS_FULL_SCALE - 585 * e)
    assert out.volts == pytest.approx(VOLTS_FULL_SCALE)
    out = law.update(-e, dt)
    assert out.volts < VOLTS_FULL_SCALE - 585 * e
    law.reset()
    for _ in range(100000):
        out = law.update(-e, dt)
    assert law.integral_volts == pytest.approx(-VOLTS_FULL_SCALE + 585 * e)


def test_demand_never_exceeds_10_volts():
    rng = np.random.default_rng(3)
    errors = rng.uniform(-0.12, 0.12, 2000) * 10.0 ** rng.integers(-6, 1, 2000)
    for name in LAW_NAMES:
        law = make_law(name)
        for e in errors:
            assert abs(law.update(float(e), 1e-3).volts) <= VOLTS_FULL_SCALE


def test_kp_max_keeps_gain_margin_on_the_linear_model():
    """Appendix E Eq. 4; appendix D 7.3 quotes 26 dB at 585 and 10 dB at 3585."""
    plant = control.tf([141400, 141400 * 145.9],
                       np.polymul([1, 0], np.polymul([1, 183.6, 1.73e4], [1, 39.04, 8.783e4])))
    for kp, quoted_db in ((585, 26), (3585, 10)):
        gm = control.margin(kp * plant)[0]
        assert 20 * math.log10(gm) == pytest.approx(quoted_db, abs=0.5)
    gm = control.margin(KP_MAX * plant)[0]
    assert 20 * math.log10(gm) > 6
    assert np.all(control.poles(control.feedback(KP_MAX * plant)).real < 0)


@pytest.mark.parametrize(('name', 'params', 'fragment'), [
    ('proportional', {'kp': 0.0}, 'kp = 0'),
    ('proportional', {'kp': -585.0}, 'kp'),
    ('proportional', {'kp': math.nan}, 'kp must be finite'),
    ('proportional', {'kp': '585'}, 'kp must be a number'),
    ('proportional', {'motor_speed_threshold': 50.0}, 'motor_speed_threshold'),
    ('switched_gain', {'switched_gain_threshold': 0.0}, 'switched_gain_threshold'),
    ('switched_gain', {'switched_gain': -1.0}, 'switched_gain = -1'),
    ('switched_gain', {'switched_gain': 4500.0}, 'kp \\+ switched_gain'),
    ('nonlinear_pi', {'ki': -500.0}, 'ki'),
    ('nonlinear_pi', {'integrator_threshold': 0.01}, 'integrator_threshold'),
    ('fuzzy', {'fis_file': 3}, 'fis_file must be a string'),
    ('fuzzy', {'fis_output': 'volts'}, 'fis_output must be one of'),
    ('fuzzy', {'gain': 1.0}, "unknown parameter.*'gain'"),
    ('pid', {}, "unknown control law 'pid'"),
])
def test_bad_parameters_raise_naming_them(name, params, fragment):
    with pytest.raises(ValueError, match=fragment):
        make_law(name, **params)


def _fis_text(inputs, kind='sugeno', out_range='[-10 10]', out_mfs=None, rules=None):
    """A small .fis: inputs as (name, range) with two sets each, one output."""
    lines = [f"[System]\nName='t'\nType='{kind}'\nNumInputs={len(inputs)}\nNumOutputs=1",
             f"NumRules={len(rules)}\nAndMethod='min'\nOrMethod='max'\nImpMethod='min'",
             f"AggMethod='max'\nDefuzzMethod='{'wtaver' if kind == 'sugeno' else 'centroid'}'"]
    for i, (name, span) in enumerate(inputs, start=1):
        lines.append(f"[Input{i}]\nName='{name}'\nRange={span}\nNumMFs=2\n"
                     "MF1='lo':'trapmf',[-1e9 -1e9 -1 1]\nMF2='hi':'trapmf',[-1 1 1e9 1e9]")
    lines.append(f"[Output1]\nName='u'\nRange={out_range}\nNumMFs={len(out_mfs)}")
    lines += [f'MF{j}={mf}' for j, mf in enumerate(out_mfs, start=1)]
    lines.append('[Rules]')
    lines += rules
    return '\n'.join(lines) + '\n'


def test_fuzzy_law_rejects_a_three_input_system(tmp_path):
    path = tmp_path / 'three.fis'
    path.write_text(_fis_text([('a', '[0 1]'), ('b', '[0 1]'), ('c', '[0 1]')],
                              out_mfs=["'c':'constant',[1]"], rules=['1 1 1, 1 (1) : 1']))
    with pytest.raises(ValueError, match='fis_file: the fuzzy law needs a one- or two-input'):
        make_law('fuzzy', fis_file=str(path))


def test_fuzzy_law_two_input_control_output_uses_error_and_rate(tmp_path):
    # u = 2 V when e is 'hi' (e > 1 m, fully) and de/dt is 'hi', else -2 V: wtaver of constants
    path = tmp_path / 'pd.fis'
    path.write_text(_fis_text([('e', '[-5 5]'), ('de', '[-100 100]')],
                              out_mfs=["'neg':'constant',[-2]", "'pos':'constant',[2]"],
                              rules=['2 2, 2 (1) : 1', '-2 0, 1 (1) : 1', '0 -2, 1 (1) : 1']))
    law = make_law('fuzzy', fis_file=str(path), fis_output='control', motor_speed_threshold=0.0)
    first = law.update(3.0, 0.001)  # no rate at the first step: de/dt = 0 is 'hi' at 1/2
    assert first.volts == pytest.approx((2 * 0.5 - 2 * 0.5) / 1.0)
    rising = law.update(3.5, 0.001)  # de/dt = 500 m/s: 'hi' fully
    assert rising.volts == pytest.approx(2.0)
    assert rising.gain == pytest.approx(2.0 / 3.5)
    falling = law.update(3.0, 0.001)  # de/dt = -500 m/s: not 'hi', rule 3 fires
    assert falling.volts == pytest.approx(-2.0)
    law.reset()
    assert law.update(3.5, 0.001).volts == pytest.approx(0.0)


def test_fuzzy_law_mamdani_gain_with_signed_input_and_threshold(tmp_path):
    # A Mamdani gain of e: about 500 V/m for negative errors, about 1000 V/m for positive.
    path = tmp_path / 'gain.fis'
    path.write_text(_fis_text([('e', '[-1 1]')], kind='mamdani', out_range='[0 1500]',
                              out_mfs=["'low':'trimf',[0 500 1000]",
                                       "'high':'trimf',[500 1000 1500]"],
                              rules=['1, 1 (1) : 1', '2, 2 (1) : 1']))
    law = make_law('fuzzy', fis_file=str(path))
    # centroids on the 101-point grid (15 V/m apart) of the two triangles
    assert law.gain(-5.0) == pytest.approx(500.0, abs=1.0)
    assert law.gain(5.0) == pytest.approx(1000.0, abs=1.0)
    step = law.update(2e-3, 0.001)  # halfway between the sets: a gain between the two
    assert 600.0 < step.gain < 900.0
    assert step.volts == pytest.approx(step.gain * 2e-3)
    tiny = law.update(-1e-6, 0.001)  # 0.0005 V is below 1 rpm (0.0025 V): raised, sign kept
    assert tiny.threshold_raised and tiny.volts == pytest.approx(-1.0 / 400.0)
    assert law.update(1.0, 0.001).volts == 10.0


@pytest.mark.parametrize('name', ['proportional', 'switched_gain', 'fuzzy'])
def test_memoryless_laws_give_a_repeated_error_the_output_of_a_fresh_law(name):
    law = make_law(name)
    errors = [3e-6, 3e-6, -2e-4, -2e-4, 0.0, -0.0, -0.0, 0.0, 0.02, 3e-6]
    for error in errors:
        out, fresh = law.update(error, 1e-3), make_law(name).update(error, 1e-3)
        assert out == fresh
        assert math.copysign(1.0, out.volts) == math.copysign(1.0, fresh.volts)


@pytest.mark.parametrize('name', LAW_NAMES)
def test_update_rejects_non_finite_error_and_negative_dt(name):
    law = make_law(name)
    for error in (math.inf, -math.inf, math.nan):
        with pytest.raises(ValueError, match='error must be finite'):
            law.update(error, 1e-3)
    for dt in (-1e-3, math.inf, math.nan):
        with pytest.raises(ValueError, match='dt must be'):
            law.update(1e-6, dt)


def test_parameter_specs_describe_every_parameter():
    for name in LAW_NAMES:
        specs = parameter_specs(name)
        law = make_law(name)
        assert [s.name for s in specs] == [f.name for f in fields(law.params)]
        for spec in specs:
            assert spec.description
            assert getattr(law.params, spec.name) == spec.default
            if isinstance(spec.default, float):
                assert spec.minimum <= spec.default <= spec.maximum
                assert spec.unit
                with pytest.raises(ValueError, match=spec.name):
                    make_law(name, **{spec.name: spec.maximum * 2 + 1})
    fuzzy = {s.name: s for s in parameter_specs('fuzzy')}
    assert fuzzy['motor_speed_threshold'].default == 1.0
    assert {s.name: s for s in parameter_specs('switched_gain')}[
        'motor_speed_threshold'].default == 0.0
