import math

import numpy as np
import pytest
import skfuzzy

from eha_controller.fis import config_path, load_system
from eha_controller.fuzzy import (
    InputVariable,
    MembershipFunction,
    OutputFunction,
    OutputVariable,
    Rule,
    SugenoSystem,
    Term,
)


def skfuzzy_membership(mf, x):
    """Membership from scikit-fuzzy (its argument order, not MATLAB's) of any-shape ``x``."""
    x = np.asarray(x, dtype=float)
    return skfuzzy_membership_1d(mf, x.ravel()).reshape(x.shape)


def skfuzzy_membership_1d(mf, x):
    p = mf.params
    if mf.kind == 'gaussmf':
        return skfuzzy.gaussmf(x, p[1], p[0])
    if mf.kind == 'gauss2mf':
        return skfuzzy.gauss2mf(x, p[1], p[0], p[3], p[2])
    if mf.kind == 'trimf':
        return skfuzzy.trimf(x, list(p))
    if mf.kind == 'trapmf':
        return skfuzzy.trapmf(x, list(p))
    return skfuzzy.gbellmf(x, p[0], p[1], p[2])


def reference_sugeno(system, xs):
    """Hand-coded Sugeno weighted average of output 1 over arrays ``xs`` with skfuzzy sets."""
    ops = {
        'min': np.fmin, 'max': np.fmax, 'prod': np.multiply,
        'probor': lambda a, b: a + b - a * b,
    }
    num = np.zeros_like(xs[0])
    den = np.zeros_like(xs[0])
    for rule in system.rules:
        join = ops[system.and_method if rule.connection == 'and' else system.or_method]
        w = None
        for term in rule.antecedent:
            mu = skfuzzy_membership(system.inputs[term.input].mfs[term.mf], xs[term.input])
            mu = 1.0 - mu if term.negated else mu
            w = mu if w is None else join(w, mu)
        w = w * rule.weight
        index = rule.consequent[0]
        if index is None:
            continue
        fn = system.outputs[0].mfs[index]
        z = np.full_like(xs[0], fn.params[-1])
        if fn.kind == 'linear':
            for a, x in zip(fn.params[:-1], xs, strict=True):
                z = z + a * x
        num += w * z
        den += w
    if system.defuzz_method == 'wtsum':
        value = num
    else:
        value = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    return np.where(den > 0, value, 0.5 * sum(system.outputs[0].range))


MF_CASES = [
    MembershipFunction('g', 'gaussmf', (0.3, 0.2)),
    MembershipFunction('g2', 'gauss2mf', (0.2, -0.3, 0.4, 0.5)),
    MembershipFunction('g2point', 'gauss2mf', (0.2, 0.1, 0.4, 0.1)),
    MembershipFunction('tri', 'trimf', (-0.5, 0.1, 0.6)),
    MembershipFunction('tri_left_shoulder', 'trimf', (-0.5, -0.5, 0.6)),
    MembershipFunction('tri_right_shoulder', 'trimf', (-0.5, 0.6, 0.6)),
    MembershipFunction('trap', 'trapmf', (-0.8, -0.2, 0.3, 0.9)),
    MembershipFunction('trap_shoulders', 'trapmf', (-0.8, -0.8, 0.3, 0.3)),
    MembershipFunction('bell', 'gbellmf', (0.4, 2.5, -0.1)),
]


@pytest.mark.parametrize('mf', MF_CASES, ids=lambda mf: mf.name)
def test_membership_functions_match_scikit_fuzzy(mf):
    x = np.union1d(np.linspace(-1.5, 1.5, 3001), [p for p in mf.params if abs(p) < 1.5])
    expected = skfuzzy_membership(mf, x)
    np.testing.assert_allclose(mf(x), expected, rtol=0, atol=1e-12)
    scalar = mf.scalar()
    np.testing.assert_allclose([scalar(v) for v in x], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(('kind', 'params', 'message'), [
    ('gaussmf', (0.0, 1.0), 'sigma'),
    ('gaussmf', (1.0,), 'takes 2'),
    ('gauss2mf', (0.1, 0.0, 0.0, 1.0), 'sigma1 and sigma2'),
    ('trimf', (0.0, 2.0, 1.0), 'a <= b <= c'),
    ('trapmf', (0.0, 1.0, 0.5, 2.0), 'a <= b <= c <= d'),
    ('gbellmf', (0.0, 2.0, 0.0), 'gbellmf'),
    ('custommf', (1.0, 0.0), 'unknown type'),
    ('gbellmf', (1.0, 0.0, 0.0), 'gbellmf'),
    ('gaussmf', (math.nan, 0.0), 'finite'),
])
def test_membership_function_validation(kind, params, message):
    with pytest.raises(ValueError, match=message):
        MembershipFunction('bad', kind, params)


def two_input_first_order(and_method='prod', or_method='probor', defuzz='wtaver'):
    x = InputVariable('x', (-1.0, 1.0), (
        MembershipFunction('neg', 'trapmf', (-1.5, -1.0, -0.4, 0.1)),
        MembershipFunction('zero', 'gbellmf', (0.3, 2.0, 0.0)),
        MembershipFunction('pos', 'gauss2mf', (0.25, 0.4, 0.5, 1.0)),
    ))
    y = InputVariable('y', (0.0, 10.0), (
        MembershipFunction('low', 'trimf', (-5.0, 0.0, 6.0)),
        MembershipFunction('high', 'gaussmf', (2.5, 10.0)),
    ))
    out = OutputVariable('u', (-20.0, 20.0), (
        OutputFunction('a', 'linear', (2.0, -1.0, 3.0)),
        OutputFunction('b', 'linear', (-4.0, 0.5, 0.0)),
        OutputFunction('c', 'constant', (7.5,)),
    ))
    rules = (
        Rule((Term(0, 0), Term(1, 0)), (0,)),
        Rule((Term(0, 1), Term(1, 1, negated=True)), (1,), weight=0.5),
        Rule((Term(0, 2), Term(1, 1)), (2,), connection='or'),
        Rule((Term(1, 0, negated=True),), (1,), weight=0.8),
    )
    return SugenoSystem('two_input', (x, y), (out,), rules, and_method, or_method, defuzz)


SYSTEMS = {
    'two_input_prod_probor_wtaver': two_input_first_order(),
    'two_input_min_max_wtsum': two_input_first_order('min', 'max', 'wtsum'),
}


@pytest.mark.parametrize('name', SYSTEMS)
def test_two_input_systems_match_reference(name):
    system = SYSTEMS[name]
    assert system.order == 1
    x, y = np.meshgrid(np.linspace(-1.2, 1.2, 121), np.linspace(-1.0, 11.0, 97))
    expected = reference_sugeno(system, [x, y])
    np.testing.assert_allclose(system.evaluate_array([x, y]), expected, rtol=0, atol=1e-9)
    for xi, yi, e in zip(x.flat[::37], y.flat[::37], expected.flat[::37], strict=True):
        assert system.evaluate((xi, yi))[0] == pytest.approx(e, abs=1e-9)


def eha_grid():
    return np.unique(np.concatenate([
        np.linspace(0.0, 2e-3, 20001), np.geomspace(1e-9, 0.12, 5000),
    ]))


def test_eha_system_matches_reference():
    system = load_system(config_path())
    x = eha_grid()
    expected = reference_sugeno(system, [x])
    np.testing.assert_allclose(system.evaluate_array([x]), expected, rtol=0, atol=1e-9)
    scalar = system.scalar()
    np.testing.assert_allclose([scalar(v) for v in x[::7]], expected[::7], rtol=0, atol=1e-9)
    np.testing.assert_allclose([system.evaluate((v,))[0] for v in x[::97]], expected[::97],
                               rtol=0, atol=1e-9)


def floodlight():
    """Thesis Fig. 5.5 / Eq. 5.8: sets chosen so 60 % light is 0.4 Normal, 0.5 Fairly Bright."""
    light = InputVariable('light', (0.0, 100.0), (
        MembershipFunction('dark', 'trapmf', (-1.0, 0.0, 5.0, 22.5)),
        MembershipFunction('fairly_dark', 'trimf', (0.0, 22.5, 45.0)),
        MembershipFunction('normal', 'trimf', (20.0, 45.0, 70.0)),
        MembershipFunction('fairly_bright', 'trimf', (50.0, 70.0, 90.0)),
        MembershipFunction('bright', 'trapmf', (70.0, 95.0, 100.0, 101.0)),
    ))
    power = OutputVariable('power', (0.0, 100.0), (
        OutputFunction('off', 'constant', (0.0,)),
        OutputFunction('low', 'constant', (25.0,)),
        OutputFunction('medium', 'constant', (50.0,)),
        OutputFunction('high', 'constant', (100.0,)),
    ))
    rules = (
        Rule((Term(0, 4),), (0,)),
        Rule((Term(0, 3), Term(0, 2)), (1,), connection='or'),
        Rule((Term(0, 2), Term(0, 1)), (2,), connection='or'),
        Rule((Term(0, 0),), (3,)),
    )
    return SugenoSystem('floodlight', (light,), (power,), rules, 'min', 'max', 'wtaver')


def test_floodlight_sugeno_example_eq_5_8():
    system = floodlight()
    memberships = [mf(60.0) for mf in system.inputs[0].mfs]
    np.testing.assert_allclose(memberships, [0.0, 0.0, 0.4, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(system.firing_strengths((60.0,)), [0.0, 0.5, 0.4, 0.0],
                               atol=1e-12)
    power = system.evaluate((60.0,))[0]
    assert round(power, 1) == 36.1
    assert system.scalar()(60.0) == pytest.approx(power, abs=1e-12)
    x = np.linspace(-5.0, 105.0, 2201)
    np.testing.assert_allclose(system.evaluate_array([x]), reference_sugeno(system, [x]),
                               rtol=0, atol=1e-9)


def test_no_rule_fired_gives_mean_of_output_range():
    system = floodlight()
    assert system.firing_strengths((150.0,)) == (0.0, 0.0, 0.0, 0.0)
    assert system.evaluate((150.0,))[0] == 50.0
    assert system.scalar()(150.0) == 50.0
    assert system.evaluate_array([[150.0, -10.0]]).tolist() == [50.0, 50.0]


def test_rules_without_output_are_skipped():
    base = two_input_first_order()
    extra = Rule((Term(0, 1),), (None,))
    system = SugenoSystem('skip', base.inputs, base.outputs, (*base.rules, extra),
                          base.and_method, base.or_method, base.defuzz_method)
    point = (0.05, 4.0)
    assert system.evaluate(point) == pytest.approx(base.evaluate(point), abs=1e-12)
    assert len(system.firing_strengths(point)) == len(base.rules) + 1


def test_system_validation():
    base = two_input_first_order()
    with pytest.raises(ValueError, match='rule 1 refers to membership function 5'):
        SugenoSystem('bad', base.inputs, base.outputs, (Rule((Term(0, 5),), (0,)),))
    with pytest.raises(ValueError, match='refers to input 2'):
        SugenoSystem('bad', base.inputs, base.outputs, (Rule((Term(2, 0),), (0,)),))
    with pytest.raises(ValueError, match='output function 3'):
        SugenoSystem('bad', base.inputs, base.outputs, (Rule((Term(0, 0),), (3,)),))
    with pytest.raises(ValueError, match='needs 3 parameters'):
        out = OutputVariable('u', (0.0, 1.0), (OutputFunction('a', 'linear', (1.0, 0.0)),))
        SugenoSystem('bad', base.inputs, (out,), (Rule((Term(0, 0),), (0,)),))
    with pytest.raises(ValueError, match='and_method'):
        SugenoSystem('bad', base.inputs, base.outputs, base.rules, and_method='max')
    with pytest.raises(ValueError, match='weight'):
        Rule((Term(0, 0),), (0,), weight=1.5)
    with pytest.raises(ValueError, match='range'):
        InputVariable('x', (1.0, 0.0), base.inputs[0].mfs)
    with pytest.raises(ValueError, match='one-input'):
        base.scalar()
    with pytest.raises(ValueError, match='expected 2 inputs'):
        base.evaluate((0.0,))
