"""Conformance of the fuzzy engine with independent references.

References: MATLAB's documented values (``evalfis`` and ``defuzz`` reference pages),
pyfuzzylite 7.1 (a twin engine built in code, :func:`fuzzy_benchmark.fuzzylite_engine`; 8.x
needs numpy < 2, which the workspace's numpy 2 rules out) and
scikit-fuzzy (its membership functions and ``defuzz``). Systems: public MATLAB/Octave example
files kept under ``data/fis`` (sources in its README) and systems written here to reach every
membership function, method, NOT, OR and rule weights. Inputs are drawn by hypothesis across
each input's range (derandomised: the same examples every run). Sugeno outputs must agree to
1e-9 relative; Mamdani outputs, on MATLAB's 101-point grid (pyfuzzylite samples the same
points, scikit-fuzzy's ``defuzz`` integrates the sampled set piecewise-linearly and
pyfuzzylite's bisector takes the point nearest half the area), to one grid step
``(hi - lo) / 100``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import fuzzylite as fl
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eha_controller.fis import FisFormatError, format_fis, load_system, parse_fis
from eha_controller.fuzzy import (
    AGG_METHODS,
    FUZZYLITE_MF_PARAMETER_COUNTS,
    IMP_METHODS,
    MAMDANI_DEFUZZ_METHODS,
    MF_PARAMETER_COUNTS,
    S_NORMS,
    T_NORMS,
    InputVariable,
    MamdaniSystem,
    MembershipFunction,
    OutputFunction,
    OutputVariable,
    Rule,
    SugenoSystem,
    Term,
    _array_norm,
    compile_formula,
    defuzzify,
)
from eha_controller.fuzzy_benchmark import fuzzylite_engine, skfuzzy_evaluator, skfuzzy_mf

DATA = Path(__file__).parent / 'data' / 'fis'
REFUSED = {
    # Octave's demo names a custom defuzzification function, which cannot be evaluated.
    'octave/investment_portfolio.fis': ("DefuzzMethod='centroid_integral' is not supported",
                                        'DefuzzMethod'),
}
EXTENDED = [  # beyond MATLAB: fuzzylite's terms, Octave's norms and hedges
    'fuzzylite/AllTerms.fis', 'fuzzylite/ObstacleAvoidance-mamdani.fis',
    'fuzzylite/ObstacleAvoidance-takagi-sugeno.fis', 'fuzzylite/investment_portfolio.fis',
    'fuzzylite/sugeno_tip_calculator.fis', 'octave/sugeno_tip_calculator.fis',
]
HEDGED = ['fuzzylite/investment_portfolio.fis', 'fuzzylite/sugeno_tip_calculator.fis',
          'octave/sugeno_tip_calculator.fis']
PUBLIC = sorted(str(p.relative_to(DATA)) for p in DATA.rglob('*.fis'))
ALL_LOADABLE = [name for name in PUBLIC if name not in REFUSED]
LOADABLE = [name for name in ALL_LOADABLE if name not in EXTENDED]

SETTINGS = settings(max_examples=60, derandomize=True, deadline=None, database=None)


def test_public_corpus_loads_and_round_trips():
    assert len(PUBLIC) == 24
    assert len(ALL_LOADABLE) == 23
    assert len(LOADABLE) == 17
    kinds = {name: load_system(DATA / name).kind for name in LOADABLE}
    assert sum(kind == 'mamdani' for kind in kinds.values()) == 7
    for name in ALL_LOADABLE:
        system = load_system(DATA / name)
        text = format_fis(system)
        assert parse_fis(text) == system, name
        assert '.000' not in text  # integers written as integers, as MATLAB's writefis
        assert format_fis(parse_fis(text)) == text


@pytest.mark.parametrize('name', sorted(REFUSED))
def test_octave_extensions_are_refused_naming_file_line_and_text(name):
    message, fragment = REFUSED[name]
    path = DATA / name
    with pytest.raises(FisFormatError, match=message) as error:
        load_system(path)
    lines = [n for n, line in enumerate(path.read_text().splitlines(), 1) if fragment in line]
    assert any(str(error.value).startswith(f'{path}:{n}: ') for n in lines), error.value


def test_decimal_rules_and_comments_read_as_matlab_readfis():
    tipper = load_system(DATA / 'fuzzylite' / 'tipper.fis')  # '1.000 1.000 , 1.000 (1.000) : 2'
    assert isinstance(tipper, MamdaniSystem)
    assert tipper.rules[0] == Rule((Term(0, 0), Term(1, 0)), (0,), 1.0, 'or')
    assert tipper.rules[1] == Rule((Term(0, 1),), (1,), 1.0, 'and')
    assert tipper.inputs[1].mfs[0] == MembershipFunction('rancid', 'trapmf', (0, 0, 1, 3))
    heart = load_system(DATA / 'octave' / 'heart_disease_risk.fis')  # '##' comments, spaces
    assert heart.name == 'Heart-Disease-Risk'
    assert [len(v.mfs) for v in heart.inputs] == [5, 3]
    assert heart.outputs[0].mfs[1] == OutputFunction('Low-Risk', 'constant', (2.5,))


def test_unused_input_and_zero_output_range_load():
    text = (DATA / 'fuzzylite' / 'tippersg.fis').read_text()
    text = text.replace('Range=[-30.000 30.000]', 'Range=[0 0]')
    text = text.replace('NumInputs=2', 'NumInputs=3').replace('[Output1]', (
        "[Input3]\nName='unused'\nRange=[0 1]\nNumMFs=0\n\n[Output1]"))
    text = text.replace(' , ', ' 0 , ').replace("'linear',[0.000 0.000 ", "'linear',[0 0 0 ")
    system = parse_fis(text, 'unused.fis')
    assert system.inputs[2].mfs == ()
    assert system.outputs[0].range == (0.0, 0.0)
    assert system.evaluate((5.0, 5.0, 0.3)) == pytest.approx(
        load_system(DATA / 'fuzzylite' / 'tippersg.fis').evaluate((5.0, 5.0)), rel=1e-12)
    assert parse_fis(format_fis(system)) == system


@pytest.mark.parametrize(('point', 'expected'), [((2, 1), 7.0169), ((4, 5), 14.4585),
                                                 ((7, 8), 20.3414)])
def test_tipper_gives_matlabs_documented_evalfis_output(point, expected):
    system = load_system(DATA / 'fuzzylogic_jl' / 'tipper.fis')
    assert system.evaluate(point)[0] == pytest.approx(expected, abs=5e-5)


def test_defuzzify_gives_matlabs_documented_values():
    x = np.linspace(-10, 10, 201)  # -10:0.1:10
    mf = MembershipFunction('t', 'trapmf', (-10, -8, -4, 7))(x)
    assert defuzzify(x, mf, 'centroid') == pytest.approx(-3.2857, abs=5e-5)
    x = np.arange(-1.0, 1.01, 0.5)
    assert defuzzify(x, np.array([0.1, 0.8, 0.8, 0.8, 0.1]), 'mom') == pytest.approx(0.0)


def test_a_maximum_tied_in_exact_arithmetic_stays_tied():
    # probor(1, b) = 1 + b - b is 1 exactly, but rounds to 1 - 1.1e-16 for some b: all five
    # points are maxima, whichever way each rounded.
    b = np.linspace(0.0, 1.0, 101)
    grades = 1.0 + b - b
    pick = np.flatnonzero(grades != 1.0)[:2]
    mu = np.array([1.0, grades[pick[0]], 1.0, grades[pick[1]], 1.0])
    assert (mu != 1.0).sum() == 2
    x = np.array([0.0, 1.0, 2.0, 3.0, 10.0])
    assert defuzzify(x, mu, 'mom') == pytest.approx(3.2)
    assert (defuzzify(x, mu, 'som'), defuzzify(x, mu, 'lom')) == (0.0, 10.0)


def test_no_rule_fired_gives_the_middle_of_the_range():
    system = load_system(DATA / 'fuzzylite' / 'tank.fis')
    lo, hi = system.inputs[0].range
    far = MamdaniSystem(system.name, system.inputs, system.outputs, system.rules[:1],
                        system.and_method, system.or_method, system.imp_method,
                        system.agg_method, system.defuzz_method)
    term = far.rules[0].antecedent[0]
    mf = far.inputs[term.input].mfs[term.mf]
    assert mf.kind in ('trimf', 'gaussmf')
    x = [0.5 * (v.range[0] + v.range[1]) for v in far.inputs]
    x[term.input] = 1e6 * (hi - lo)
    strengths = far.firing_strengths(x)
    assert strengths[0] == pytest.approx(0.0, abs=1e-300)
    assert far.evaluate(x)[0] == pytest.approx(0.5 * sum(far.outputs[0].range))


# Membership functions against scikit-fuzzy and pyfuzzylite ----------------------------------

MF_CASES = {
    'trimf': (-1.0, 0.5, 2.0),
    'trapmf': (-1.0, 0.0, 0.5, 2.0),
    'gaussmf': (0.7, 0.3),
    'gauss2mf': (0.4, -0.5, 0.9, 0.8),
    'gbellmf': (0.8, 2.5, 0.2),
    'sigmf': (3.0, 0.5),
    'dsigmf': (5.0, -1.0, 5.0, 1.0),
    'psigmf': (4.0, -1.0, -6.0, 1.2),
    'smf': (-1.0, 1.5),
    'zmf': (-1.5, 1.0),
    'pimf': (-2.0, -0.5, 0.5, 2.5),
}


def _fuzzylite_mf(mf):
    system = SugenoSystem('mf', (InputVariable('x', (-3, 3), (mf,)),),
                          (OutputVariable('y', (0, 1), (OutputFunction('c', 'constant', (1,)),)),),
                          (Rule((Term(0, 0),), (0,)),))
    return fuzzylite_engine(system).input_variables[0].terms[0]


MF_EXTRA = [
    ('dsigmf', (5.0, 1.0, 5.0, -1.0)),  # sigmf1 < sigmf2: MATLAB's magnitude of the difference
    ('psigmf', (-3.0, 0.0, -1.0, 1.0)),
]


def test_every_matlab_membership_function_is_covered():
    assert set(MF_CASES) == set(MF_PARAMETER_COUNTS)


@pytest.mark.parametrize(('kind', 'params'), sorted(MF_CASES.items()) + MF_EXTRA)
@SETTINGS
@given(x=st.floats(-3.0, 3.0))
def test_membership_functions_match_skfuzzy_and_fuzzylite(kind, params, x):
    mf = MembershipFunction('m', kind, params)
    ours = mf.scalar()(x)
    assert float(mf(np.array([x]))[0]) == pytest.approx(ours, rel=1e-12, abs=1e-15)
    assert float(skfuzzy_mf(mf)(np.array([x]))[0]) == pytest.approx(ours, rel=1e-9, abs=1e-15)
    assert float(_fuzzylite_mf(mf).membership(x)) == pytest.approx(ours, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize(('kind', 'params', 'x', 'expected'), [
    ('trimf', (0, 0, 10), 0.0, 1.0),   # a == b: the peak is at a
    ('trimf', (0, 5, 5), 5.0, 1.0),
    ('trapmf', (0, 0, 1, 3), 0.0, 1.0),
    ('trapmf', (0, 1, 3, 3), 3.0, 1.0),
    ('smf', (2, 2), 2.0, 1.0),         # a >= b: a step at (a + b) / 2, 1 from there on
    ('smf', (3, 1), 1.9, 0.0),
    ('smf', (3, 1), 2.0, 1.0),
    ('zmf', (3, 1), 2.0, 1.0),         # a >= b: 1 up to and including (a + b) / 2
    ('zmf', (3, 1), 2.1, 0.0),
    ('smf', (0, 4), 1.0, 0.125),       # 2 ((x - a) / (b - a))^2
    ('zmf', (0, 4), 3.0, 0.125),
    ('pimf', (0, 2, 4, 8), 6.0, 0.5),
    ('sigmf', (2, 4), 4.0, 0.5),
    ('sigmf', (-1e3, 0), 10.0, 0.0),   # no overflow far out
    ('sigmf', (1e3, 0), 10.0, 1.0),
    ('sigmf', (1e3, 0), -10.0, 0.0),
    ('gbellmf', (1e-3, 200, 0), 1e6, 0.0),
])
def test_membership_edge_cases_as_matlab(kind, params, x, expected):
    mf = MembershipFunction('m', kind, params)
    assert mf.scalar()(x) == pytest.approx(expected, abs=1e-12)
    assert float(mf(np.array([x]))[0]) == pytest.approx(expected, abs=1e-12)


# Systems ---------------------------------------------------------------------------------------

def _input(name, lo, hi, kinds):
    """An input over [lo, hi] with one set of each kind spread across it."""
    span = hi - lo
    centres = np.linspace(lo, hi, len(kinds))
    step = span / max(len(kinds) - 1, 1)
    mfs = []
    for j, (kind, c) in enumerate(zip(kinds, centres, strict=True)):
        w = step
        params = {
            'trimf': (c - w, c, c + w),
            'trapmf': (c - w, c - 0.3 * w, c + 0.3 * w, c + w),
            'gaussmf': (0.5 * w, c),
            'gauss2mf': (0.4 * w, c - 0.2 * w, 0.6 * w, c + 0.2 * w),
            'gbellmf': (0.6 * w, 2.0, c),
            'sigmf': (4.0 / w, c),
            'dsigmf': (6.0 / w, c - 0.5 * w, 6.0 / w, c + 0.5 * w),
            'psigmf': (6.0 / w, c - 0.5 * w, -6.0 / w, c + 0.5 * w),
            'smf': (c - w, c + w),
            'zmf': (c - w, c + w),
            'pimf': (c - w, c - 0.2 * w, c + 0.2 * w, c + w),
        }[kind]
        mfs.append(MembershipFunction(f'{kind}{j}', kind, params))
    return InputVariable(name, (lo, hi), tuple(mfs))


def _rules(n_sets, n_out_sets, n_outputs=1):
    """AND and OR rules with NOT, don't-care and weights over two inputs."""
    rules = []
    for i in range(n_sets[0]):
        for j in range(n_sets[1]):
            k = (i + j) % n_out_sets
            connection = 'or' if (i + j) % 3 == 2 else 'and'
            terms = [Term(0, i, negated=(i == j == 1))]
            if (i, j) != (0, 1):
                terms.append(Term(1, j))
            weight = 1.0 if (i * j) % 2 == 0 else 0.6
            rules.append(Rule(tuple(terms), (k,) * n_outputs, weight, connection))
    return tuple(rules)


def sugeno_systems():
    x = _input('x', -2.0, 3.0, ['trimf', 'gaussmf', 'sigmf', 'pimf'])
    y = _input('y', 0.0, 10.0, ['gbellmf', 'dsigmf', 'zmf'])
    z = _input('z', -1.0, 1.0, ['smf', 'psigmf', 'gauss2mf', 'trapmf'])
    linear = OutputVariable('u', (-20.0, 20.0), (
        OutputFunction('a', 'linear', (1.5, -0.2, 3.0)),
        OutputFunction('b', 'constant', (-4.0,)),
        OutputFunction('c', 'linear', (-0.5, 0.8, -1.0)),
    ))
    systems = []
    for and_method, or_method, defuzz in (('min', 'max', 'wtaver'), ('prod', 'probor', 'wtsum'),
                                          ('prod', 'max', 'wtaver')):
        systems.append(SugenoSystem(f'sg_{and_method}_{or_method}_{defuzz}', (x, y),
                                    (linear,), _rules((4, 3), 3), and_method, or_method, defuzz))
    systems.append(SugenoSystem('sg_zx', (z, x), (linear,), _rules((4, 4), 3), 'min', 'probor'))
    return systems


def mamdani_systems():
    x = _input('x', -2.0, 3.0, ['trimf', 'gaussmf', 'trapmf'])
    y = _input('y', 0.0, 10.0, ['gbellmf', 'smf', 'pimf'])
    out = _input('u', -5.0, 5.0, ['trapmf', 'gaussmf', 'trimf', 'gbellmf'])
    u = OutputVariable('u', out.range, out.mfs)
    v = OutputVariable('v', (0.0, 1.0), _input('v', 0.0, 1.0, ['zmf', 'pimf', 'smf']).mfs)
    systems = []
    for imp in IMP_METHODS:
        for agg in AGG_METHODS:
            for defuzz in MAMDANI_DEFUZZ_METHODS:
                systems.append(MamdaniSystem(f'mam_{imp}_{agg}_{defuzz}', (x, y), (u,),
                                             _rules((3, 3), 4), 'min', 'max', imp, agg, defuzz))
    rules = list(_rules((3, 3), 3, n_outputs=2))
    rules[4] = Rule(rules[4].antecedent, rules[4].consequent, 0.8, 'and', negated_outputs=(1,))
    outputs = (OutputVariable('u', u.range, u.mfs[:3]), v)
    systems.append(MamdaniSystem('mam_two_outputs_not', (x, y), outputs, tuple(rules), 'prod',
                                 'probor', 'prod', 'max', 'centroid'))
    systems.append(MamdaniSystem('mam_two_outputs', (x, y), outputs, _rules((3, 3), 3, 2),
                                 'prod', 'probor', 'prod', 'probor', 'bisector'))
    return systems


WRITTEN = {s.name: s for s in sugeno_systems() + mamdani_systems()}


def _system(name):
    return WRITTEN[name] if name in WRITTEN else load_system(DATA / name)


def _points(draw, system):
    return tuple(draw(st.floats(*var.range)) for var in system.inputs)


def _check(system, ours, reference, what, k):
    lo, hi = system.outputs[k].range
    if isinstance(system, SugenoSystem):
        scale = max(abs(lo), abs(hi), 1.0)
        assert math.isclose(ours, reference, rel_tol=1e-9, abs_tol=1e-9 * scale), (what, k)
    else:
        step = (hi - lo) / 100
        if what == 'scikit-fuzzy' and system.defuzz_method == 'bisector':
            # MATLAB takes the first grid point at or past half the summed samples: up to a
            # step past the interpolated bisector, and the two areas differ by up to half a
            # step's worth (rectangles against trapezoids).
            step *= 1.5
        assert abs(ours - reference) <= step * (1 + 1e-9), (what, k, ours, reference, step)


def _fuzzylite_outputs(engine, x):
    for variable, value in zip(engine.input_variables, x, strict=True):
        variable.value = value
    engine.process()
    return [float(np.asarray(v.value).reshape(-1)[0]) for v in engine.output_variables]


SYSTEM_NAMES = LOADABLE + sorted(WRITTEN)
FUZZYLITE_NAMES = [
    name for name in SYSTEM_NAMES
    if name != 'mam_two_outputs_not' and getattr(WRITTEN.get(name), 'defuzz_method', '') != 'mom'
]
"""pyfuzzylite negates a consequent's activation degree, MATLAB its set; and pyfuzzylite 7's
mean of maximum is the middle of the first maximal plateau, MATLAB's the mean of every grid
point at the maximum. Those systems are checked against scikit-fuzzy only."""


def test_conformance_covers_every_method():
    mamdani = [s for s in WRITTEN.values() if isinstance(s, MamdaniSystem)]
    assert {(s.imp_method, s.agg_method, s.defuzz_method) for s in mamdani} >= {
        (i, a, d) for i in IMP_METHODS for a in AGG_METHODS for d in MAMDANI_DEFUZZ_METHODS}
    sugeno = [s for s in WRITTEN.values() if isinstance(s, SugenoSystem)]
    assert {s.defuzz_method for s in sugeno} == {'wtaver', 'wtsum'}
    assert {s.and_method for s in sugeno} == {'min', 'prod'}
    assert {s.or_method for s in sugeno} == {'max', 'probor'}
    kinds = {mf.kind for s in WRITTEN.values() for v in (*s.inputs, *s.outputs) for mf in v.mfs}
    assert kinds >= set(MF_PARAMETER_COUNTS)


@pytest.mark.parametrize('name', FUZZYLITE_NAMES)
@SETTINGS
@given(data=st.data())
def test_outputs_match_pyfuzzylite(name, data):
    system = _system(name)
    engine = _fuzzylite_twin(name)
    x = _points(data.draw, system)
    ours = system.evaluate(x)
    for k, reference in enumerate(_fuzzylite_outputs(engine, x)):
        _check(system, ours[k], reference, 'pyfuzzylite', k)


@pytest.mark.parametrize('name', SYSTEM_NAMES)
@SETTINGS
@given(data=st.data())
def test_outputs_match_skfuzzy(name, data):
    system = _system(name)
    evaluators = _skfuzzy_twin(name)
    x = _points(data.draw, system)
    ours = system.evaluate(x)
    for k, evaluate in enumerate(evaluators):
        _check(system, ours[k], evaluate(*x), 'scikit-fuzzy', k)


_TWINS: dict[str, object] = {}


def _fuzzylite_twin(name):
    key = f'fl:{name}'
    if key not in _TWINS:
        _TWINS[key] = fuzzylite_engine(_system(name))
    return _TWINS[key]


def _skfuzzy_twin(name):
    key = f'sk:{name}'
    if key not in _TWINS:
        system = _system(name)
        _TWINS[key] = [skfuzzy_evaluator(system, k) for k in range(len(system.outputs))]
    return _TWINS[key]


def test_fuzzylite_twin_is_the_system():
    """The twin engine holds the same sets and rules (so agreement is not by accident)."""
    system = load_system(DATA / 'fuzzylite' / 'tipper.fis')
    engine = fuzzylite_engine(system)
    assert isinstance(engine.input_variables[0].terms[0], fl.Gaussian)
    assert [t.__class__.__name__ for t in engine.output_variables[0].terms] == ['Triangle'] * 3
    rules = [r.text for r in engine.rule_blocks[0].rules]
    assert rules[0] == 'if in1 is m1 or in2 is m1 then out1 is m1'
    assert rules[1] == 'if in1 is m2 then out1 is m2'
    weighted = fuzzylite_engine(WRITTEN['sg_min_max_wtaver']).rule_blocks[0].rules[4]
    assert weighted.text == 'if in1 is not m2 or in2 is m2 then out1 is m3 with 0.600'


# Beyond MATLAB: fuzzylite's terms, Octave's and fuzzylite's norms, functions, hedges -------

FL_MF_CASES = [
    ('rampmf', (-1.0, 2.0)), ('rampmf', (2.0, -1.0)),
    ('cosinemf', (0.5, 3.0)), ('spikemf', (0.2, 1.5)),
    ('concavemf', (-1.0, 1.0)), ('concavemf', (1.0, -1.0)),
    ('binarymf', (0.3, 1.0)), ('binarymf', (0.3, -1.0)),
    ('rectmf', (-1.0, 1.5)),
    ('discretemf', (-2.0, 0.0, -1.0, 1.0, 0.5, 0.25, 2.0, 1.0)),
]


def _fl_term(kind, params, name='m'):
    p = params
    return {
        'rampmf': lambda: fl.Ramp(name, *p), 'cosinemf': lambda: fl.Cosine(name, *p),
        'spikemf': lambda: fl.Spike(name, *p), 'concavemf': lambda: fl.Concave(name, *p),
        'binarymf': lambda: fl.Binary(name, *p), 'rectmf': lambda: fl.Rectangle(name, *p),
        'discretemf': lambda: fl.Discrete(name, list(p)),
    }[kind]()


def test_every_fuzzylite_membership_function_is_covered():
    assert {kind for kind, _ in FL_MF_CASES} == set(FUZZYLITE_MF_PARAMETER_COUNTS)


@pytest.mark.parametrize(('kind', 'params'), FL_MF_CASES)
@SETTINGS
@given(x=st.floats(-3.0, 3.0))
def test_fuzzylite_membership_functions_match_pyfuzzylite(kind, params, x):
    mf = MembershipFunction('m', kind, params)
    ours = mf.scalar()(x)
    assert float(mf(np.array([x]))[0]) == pytest.approx(ours, rel=1e-12, abs=1e-15)
    reference = float(_fl_term(kind, params).membership(x))
    assert ours == pytest.approx(reference, rel=1e-9, abs=1e-15)


FL_NORMS = {
    'min': fl.Minimum, 'prod': fl.AlgebraicProduct, 'algebraic_product': fl.AlgebraicProduct,
    'bounded_difference': fl.BoundedDifference, 'drastic_product': fl.DrasticProduct,
    'einstein_product': fl.EinsteinProduct, 'hamacher_product': fl.HamacherProduct,
    'nilpotent_minimum': fl.NilpotentMinimum,
    'max': fl.Maximum, 'probor': fl.AlgebraicSum, 'algebraic_sum': fl.AlgebraicSum,
    'bounded_sum': fl.BoundedSum, 'drastic_sum': fl.DrasticSum, 'einstein_sum': fl.EinsteinSum,
    'hamacher_sum': fl.HamacherSum, 'nilpotent_maximum': fl.NilpotentMaximum,
    'normalized_sum': fl.NormalizedSum, 'sum': fl.UnboundedSum,
}


def test_every_norm_has_a_pyfuzzylite_twin():
    assert set(FL_NORMS) == set(T_NORMS) | set(S_NORMS)


@pytest.mark.parametrize('method', sorted(FL_NORMS))
@SETTINGS
@given(a=st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0),
       b=st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0))
def test_norms_match_pyfuzzylite(method, a, b):
    fl.lib.abs_tolerance = 0.0
    ours = (T_NORMS.get(method) or S_NORMS[method])(a, b)
    reference = float(FL_NORMS[method]().compute(a, b))
    assert ours == pytest.approx(reference, rel=1e-12, abs=1e-15)
    array = _array_norm(method)(np.array([a]), np.array([b]))
    assert float(array[0]) == pytest.approx(ours, rel=1e-12, abs=1e-15)


def _extended_twin(system):
    """pyfuzzylite twin of a system with fuzzylite terms, norms and function outputs: the
    benchmark's twin of a MATLAB-only proxy, its terms and norms then swapped in code."""
    def proxy_mf(mf):
        if isinstance(mf, OutputFunction):
            return OutputFunction(mf.name, 'constant', (0.0,)) if mf.kind == 'function' else mf
        if mf.kind in FUZZYLITE_MF_PARAMETER_COUNTS:
            return MembershipFunction(mf.name, 'trimf', (0.0, 0.5, 1.0))
        return mf

    def proxy_var(var, kind):
        return kind(var.name, var.range, tuple(proxy_mf(mf) for mf in var.mfs))

    mamdani = isinstance(system, MamdaniSystem)
    inputs = tuple(proxy_var(v, InputVariable) for v in system.inputs)
    outputs = tuple(proxy_var(v, OutputVariable) for v in system.outputs)
    if mamdani:
        proxy = MamdaniSystem(system.name, inputs, outputs, system.rules, 'min', 'max', 'min',
                              'max', system.defuzz_method)
    else:
        proxy = SugenoSystem(system.name, inputs, outputs, system.rules, 'min', 'max',
                             system.defuzz_method)
    engine = fuzzylite_engine(proxy)
    names = {v.name: f'in{i}' for i, v in enumerate(system.inputs, start=1)}
    pairs = list(zip(system.inputs, engine.input_variables, strict=True)) + list(
        zip(system.outputs, engine.output_variables, strict=True))
    for var, twin in pairs:
        for j, mf in enumerate(var.mfs):
            if getattr(mf, 'kind', '') in FUZZYLITE_MF_PARAMETER_COUNTS:
                twin.terms[j] = _fl_term(mf.kind, mf.params, f'm{j + 1}')
            elif mf.kind == 'function':
                formula = mf.formula
                for name, renamed in names.items():
                    formula = re.sub(rf'\b{re.escape(name)}\b', renamed, formula)
                twin.terms[j] = fl.Function(f'm{j + 1}', formula, engine, load=True)
    block = engine.rule_blocks[0]
    block.conjunction = FL_NORMS[system.and_method]()
    block.disjunction = FL_NORMS[system.or_method]()
    if mamdani:
        block.implication = FL_NORMS[system.imp_method]()
        for twin in engine.output_variables:
            twin.aggregation = FL_NORMS[system.agg_method]()
    block.reload_rules(engine)
    return engine


def _function_system():
    x = _input('x', -2.0, 3.0, ['trimf', 'gaussmf', 'sigmf'])
    y = InputVariable('y', (0.0, 10.0), (
        MembershipFunction('r', 'rampmf', (0.0, 10.0)),
        MembershipFunction('c', 'cosinemf', (5.0, 8.0)),
        MembershipFunction('d', 'discretemf', (0.0, 1.0, 4.0, 0.2, 10.0, 0.0)),
    ))
    u = OutputVariable('u', (-20.0, 20.0), (
        OutputFunction('f', 'function', (), 'sin(x) * y + exp(0 - x^2) - sqrt(abs(y)) / 3'),
        OutputFunction('b', 'constant', (-4.0,)),
        OutputFunction('c', 'linear', (-0.5, 0.8, -1.0)),
    ))
    return SugenoSystem('sg_function', (x, y), (u,), _rules((3, 3), 3), 'einstein_product',
                        'hamacher_sum')


def _extended_mamdani():
    x = _input('x', -2.0, 3.0, ['trimf', 'gaussmf', 'trapmf'])
    y = InputVariable('y', (0.0, 10.0), (
        MembershipFunction('s', 'spikemf', (2.0, 4.0)),
        MembershipFunction('k', 'concavemf', (8.0, 5.0)),
        MembershipFunction('q', 'rectmf', (3.0, 7.0)),
    ))
    u = OutputVariable('u', (-5.0, 5.0), (
        MembershipFunction('a', 'rampmf', (0.0, -5.0)),
        MembershipFunction('b', 'cosinemf', (0.0, 4.0)),
        MembershipFunction('c', 'trimf', (0.0, 2.5, 5.0)),
    ))
    # Drastic and nilpotent norms jump where a value reaches 1 (or a + b reaches 1): as
    # implication or aggregation they would compare grid rounding, so they join premises here.
    return [MamdaniSystem(f'mam_{t}_{s}_{i}_{a}', (x, y), (u,), _rules((3, 3), 3), t, s, i, a)
            for t, s, i, a in (
                ('einstein_product', 'einstein_sum', 'einstein_product', 'einstein_sum'),
                ('hamacher_product', 'bounded_sum', 'hamacher_product', 'hamacher_sum'),
                ('bounded_difference', 'normalized_sum', 'prod', 'normalized_sum'),
                ('drastic_product', 'drastic_sum', 'min', 'bounded_sum'),
                ('nilpotent_minimum', 'nilpotent_maximum', 'bounded_difference', 'sum'))]


EXTENDED_WRITTEN = {s.name: s for s in [_function_system(), *_extended_mamdani()]}
FL_EXTENDED = [n for n in EXTENDED if n not in HEDGED] + sorted(EXTENDED_WRITTEN)
"""Octave's hedges have no pyfuzzylite twin (its Extremely is not mu^3): those files are
checked against Octave's algorithm written out below."""


def _extended_system(name):
    return EXTENDED_WRITTEN[name] if name in EXTENDED_WRITTEN else load_system(DATA / name)


@pytest.mark.parametrize('name', FL_EXTENDED)
@SETTINGS
@given(data=st.data())
def test_extended_systems_match_pyfuzzylite(name, data):
    system = _extended_system(name)
    key = f'flx:{name}'
    if key not in _TWINS:
        _TWINS[key] = _extended_twin(system)
    x = _points(data.draw, system)
    ours = system.evaluate(x)
    for k, reference in enumerate(_fuzzylite_outputs(_TWINS[key], x)):
        if math.isnan(reference):
            continue  # pyfuzzylite: no rule fired (we give the middle of the range)
        _check(system, ours[k], reference, 'pyfuzzylite', k)


_OCTAVE_NORMS = {
    'min': min, 'max': max, 'prod': lambda a, b: a * b,
    'einstein_product': lambda a, b: a * b / (2 - (a + b - a * b)),
    'einstein_sum': lambda a, b: (a + b) / (1 + a * b),
    'sum': lambda a, b: a + b,
}


def _octave_evalfis(system, x):
    """Octave's evalfis written out (fuzzify_input, eval_firing_strength, eval_rules_*):
    hedged membership ``mu ** h`` then NOT; Sugeno consequent height ``w ** (1 / h)``."""
    strengths = []
    for rule in system.rules:
        mus = []
        for t in rule.antecedent:
            mu = system.inputs[t.input].mfs[t.mf].scalar()(x[t.input])
            mu = mu ** t.hedge if t.hedge else mu
            mus.append(1 - mu if t.negated else mu)
        join = _OCTAVE_NORMS[system.and_method if rule.connection == 'and' else
                             system.or_method]
        w = mus[0]
        for mu in mus[1:]:
            w = join(w, mu)
        strengths.append(rule.weight * w)
    result = []
    for k, out in enumerate(system.outputs):
        if isinstance(system, SugenoSystem):
            num = den = 0.0
            for rule, w in zip(system.rules, strengths, strict=True):
                if rule.consequent[k] is None or w == 0:
                    continue
                h = rule.output_hedges[k] if rule.output_hedges else 0
                height = w ** (1 / h) if h else w
                fn = out.mfs[rule.consequent[k]]
                z = fn.params[-1] + sum(a * v for a, v in zip(fn.params[:-1], x, strict=False))
                num += height * z
                den += height
            result.append(num / den if den else 0.5 * sum(out.range))
            continue
        grid = np.linspace(*out.range, 101)
        mu = np.zeros(101)
        imp, agg = _OCTAVE_NORMS[system.imp_method], _OCTAVE_NORMS[system.agg_method]
        for rule, w in zip(system.rules, strengths, strict=True):
            if rule.consequent[k] is not None:
                sets = out.mfs[rule.consequent[k]](grid)
                mu = np.array([agg(m, imp(w, s)) for m, s in zip(mu, sets, strict=True)])
        result.append(float(mu @ grid / mu.sum()) if mu.sum() > 0 else 0.5 * sum(out.range))
    return result


def test_hedged_files_read_octaves_hedges():
    system = load_system(DATA / 'octave' / 'sugeno_tip_calculator.fis')
    assert system.and_method == 'einstein_product'
    assert system.rules[0].antecedent[0].hedge == 3.0  # 1.30: extremely
    assert system.rules[0].output_hedges[:2] == (3.0, 2.0)
    portfolio = load_system(DATA / 'fuzzylite' / 'investment_portfolio.fis')
    negated = [t for r in portfolio.rules for t in r.antecedent if t.hedge]
    assert negated and all(t.negated and t.hedge == 3.0 for t in negated)  # -2.3, -1.3


@pytest.mark.parametrize('name', HEDGED)
@SETTINGS
@given(data=st.data())
def test_hedged_files_match_octaves_algorithm(name, data):
    system = load_system(DATA / name)
    x = _points(data.draw, system)
    for k, (ours, reference) in enumerate(zip(system.evaluate(x), _octave_evalfis(system, x),
                                              strict=True)):
        _check(system, ours, reference, 'octave', k)


@pytest.mark.parametrize(('formula', 'x', 'expected'), [
    ('sin(inputX)/inputX', (2.0,), math.sin(2.0) / 2.0),
    ('2^3^0', None, None),
    ('-inputX^2', None, None),
    ('-(inputX^2) + 1', (3.0,), -8.0),
    ('(-inputX)^2', (3.0,), 9.0),
    ('atan2(inputX, 1) * 2 - fabs(-3)', (1.0,), 2 * math.atan2(1.0, 1) - 3),
    ('sqrt(inputX)', (-1.0,), math.nan),
    ('1/inputX', (0.0,), math.inf),
])
def test_formulas_compile_safely(formula, x, expected):
    if x is None:
        with pytest.raises(ValueError, match='ambiguous'):
            compile_formula(formula, ['inputX'])
        return
    value = compile_formula(formula, ['inputX'])(x)
    if math.isnan(expected):
        assert math.isnan(value)
    else:
        assert value == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize('formula', [
    '__import__("os").system("true")', 'inputX.real', 'open("f")', 'lambda: 1', '[1][0]',
    'inputX if 1 else 2', 'inputX ** 2', 'other + 1', 'sin(inputX, 2)', 'inputX % 2', '"a"',
    'inputX == 1', 'sin(x=1)',
])
def test_formulas_refuse_anything_else(formula):
    with pytest.raises(ValueError, match='formula'):
        compile_formula(formula, ['inputX'])


def test_function_output_is_read_and_refused_naming_file_line_and_text():
    text = (DATA / 'fuzzylite' / 'tippersg.fis').read_text()
    system = parse_fis(text.replace("'linear',[0.000 0.000 5.000]",
                                    "'function',[sin(service)/service + food^2]"))
    fn = next(f for f in system.outputs[0].mfs if f.kind == 'function')
    assert fn.formula == 'sin(service)/service + food^2'
    assert parse_fis(format_fis(system)) == system
    bad = text.replace("'linear',[0.000 0.000 5.000]", "'function',[__import__('os')]")
    if bad == text:
        pytest.skip('tippersg.fis changed')
    line = next(n for n, t in enumerate(bad.splitlines(), 1) if '__import__' in t)
    with pytest.raises(FisFormatError, match=rf"^bad\.fis:{line}: MF\d \('function'\): "
                       r"formula .*__import__"):
        parse_fis(bad, 'bad.fis')
