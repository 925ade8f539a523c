from pathlib import Path

import numpy as np
import pytest

from eha_controller.fis import (
    FisFormatError,
    config_path,
    format_fis,
    format_yaml,
    load_system,
    parse_fis,
    parse_yaml,
    save_system,
)
from eha_controller.fuzzy import MamdaniSystem, Rule, SugenoSystem, Term

CONFIG = Path(__file__).resolve().parents[1] / 'config'

# Written as MATLAB's writeFIS lays a file out; two inputs, two outputs, NOT, don't-care,
# OR connection, a fractional weight and first-order outputs.
MATLAB_FIS = """\
[System]
Name='plant'
Type='sugeno'
Version=2.0
NumInputs=2
NumOutputs=2
NumRules=3
AndMethod='prod'
OrMethod='probor'
ImpMethod='prod'
AggMethod='sum'
DefuzzMethod='wtaver'

[Input1]
Name='x'
Range=[0 10]
NumMFs=2
MF1='low':'trimf',[-5 0 5]
MF2='high':'trapmf',[2 8 10 12]

[Input2]
Name='y'
Range=[-1 1]
NumMFs=2
MF1='neg':'gaussmf',[0.5 -1]
MF2='pos':'gbellmf',[0.5 2 1]

[Output1]
Name='u'
Range=[-10 10]
NumMFs=2
MF1='flat':'constant',[2.5]
MF2='ramp':'linear',[1 -2 0.5]

[Output2]
Name='v'
Range=[0 1]
NumMFs=1
MF1='one':'constant',[1]

[Rules]
1 2, 2 1 (1) : 1
-2 0, 1 0 (0.5) : 1
2 1, 2 1 (1) : 2
"""


def test_matlab_file_parses_and_evaluates_as_computed_by_hand():
    system = parse_fis(MATLAB_FIS)
    assert [v.name for v in system.inputs] == ['x', 'y']
    assert system.rules[1].antecedent == (Term(0, 1, negated=True),)
    assert system.rules[1].consequent == (0, None)
    assert system.rules[2].connection == 'or'
    x, y = 3.0, 0.2
    low = (5 - x) / 5
    high = (x - 2) / 6
    neg = np.exp(-((y + 1) ** 2) / (2 * 0.25))
    pos = 1 / (1 + ((y - 1) / 0.5) ** 4)
    w = [low * pos, 0.5 * (1 - high), high + neg - high * neg]
    ramp = x - 2 * y + 0.5
    u = (w[0] * ramp + w[1] * 2.5 + w[2] * ramp) / sum(w)
    assert system.firing_strengths((x, y)) == pytest.approx(w, abs=1e-12)
    assert system.evaluate((x, y)) == pytest.approx((u, 1.0), abs=1e-12)


def test_fis_and_yaml_round_trips():
    system = parse_fis(MATLAB_FIS)
    assert parse_fis(format_fis(system)) == system
    assert parse_yaml(format_yaml(system)) == system
    assert format_fis(parse_fis(format_fis(system))) == format_fis(system)


def test_shipped_fis_and_yaml_hold_the_same_system(tmp_path):
    fis = load_system(CONFIG / 'eha_fuzzy.fis')
    assert load_system(CONFIG / 'eha_fuzzy.yaml') == fis
    save_system(fis, tmp_path / 'copy.fis')
    save_system(fis, tmp_path / 'copy.yml')
    assert load_system(tmp_path / 'copy.fis') == fis
    assert load_system(tmp_path / 'copy.yml') == fis
    with pytest.raises(ValueError, match='unknown fuzzy system file type'):
        save_system(fis, tmp_path / 'copy.txt')


def test_config_path_falls_back_to_the_config_beside_the_package(monkeypatch, tmp_path):
    # Without the ament index the file is looked up in config/ beside the package directory,
    # wherever the module was imported from (a source tree or an install).
    import eha_controller.fis as fis_module

    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    (tmp_path / 'config').mkdir()
    (tmp_path / 'config' / 'eha_fuzzy.fis').write_text((CONFIG / 'eha_fuzzy.fis').read_text())
    monkeypatch.setattr(fis_module, '__file__', str(tmp_path / 'eha_controller' / 'fis.py'))
    assert config_path() == tmp_path / 'config' / 'eha_fuzzy.fis'
    with pytest.raises(FileNotFoundError, match='missing.fis'):
        config_path('missing.fis')


def test_rules_with_two_terms_on_one_input_are_yaml_only():
    system = parse_fis(MATLAB_FIS)
    rule = Rule((Term(0, 0), Term(0, 1)), (0, None), connection='or')
    wide = SugenoSystem('wide', system.inputs, system.outputs, (rule,),
                        system.and_method, system.or_method)
    assert parse_yaml(format_yaml(wide)) == wide
    with pytest.raises(ValueError, match='two terms on input'):
        format_fis(wide)


def replace_line(text, old, new):
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize(('old', 'new', 'message', 'fragment'), [
    ("MF1='low':'trimf',[-5 0 5]", "MF1='low':'trimf',[-5 0 5", 'cannot parse line', "MF1='low'"),
    ("MF1='low':'trimf',[-5 0 5]", "MF1='low':'trimf',[5 0 -5]", 'a <= b <= c', "MF1='low'"),
    ("MF1='low':'trimf',[-5 0 5]", "MF1='low':'custommf',[1 0]", 'unknown type', "MF1='low'"),
    ("MF1='low':'trimf',[-5 0 5]", "MF1='low':'sigmf',[1 0 2]", 'sigmf takes 2', "MF1='low'"),
    ("MF1='low':'trimf',[-5 0 5]", "MF1='low':'trimf',[-5 a 5]", 'not a list of numbers',
     "MF1='low'"),
    ("MF2='high':'trapmf',[2 8 10 12]", "MF3='high':'trapmf',[2 8 10 12]", 'expected MF2',
     "MF3='high'"),
    ('-2 0, 1 0 (0.5) : 1', '-2, 1 0 (0.5) : 1', 'rule has 1 input indices', '-2, 1 0'),
    ('-2 0, 1 0 (0.5) : 1', '-2 0, 1 0 (0.5) : 3', 'connection must be 1', '(0.5) : 3'),
    ('-2 0, 1 0 (0.5) : 1', '-2 0, 1 0 (1.5) : 1', 'weight must be in', '(1.5)'),
    ('-2 0, 1 0 (0.5) : 1', '-3 0, 1 0 (0.5) : 1', r'membership function 3 of \[Input1\]', '-3 0'),
    ('-2 0, 1 0 (0.5) : 1', '-2 0 1 0 0.5 1', 'cannot parse rule', '-2 0 1 0 0.5 1'),
    ('Range=[0 10]', 'Range=[10 0]', 'range must be finite', '[Input1]'),
    ('Range=[0 10]', 'Range=[0 10 20]', 'Range needs 2 numbers', 'Range=[0 10 20]'),
    ('NumMFs=1', 'NumMFs=2\n', 'declares NumMFs=2', '[Output2]'),
    ("Type='sugeno'", "Type='tsukamoto'", "Type must be 'mamdani' or 'sugeno'", 'Type='),
    ("Type='sugeno'", "Type='mamdani'", "DefuzzMethod='wtaver' is not supported",
     'DefuzzMethod'),
    ('-2 0, 1 0 (0.5) : 1', '-2 0, 1 0 (0.5) : 1.5', 'index 1.5 is not an integer', ': 1.5'),
    ('-2 0, 1 0 (0.5) : 1', '-2.3 0, 0.2 0 (0.5) : 1', 'index 0.2 is not an integer', '-2.3'),
    ('-2 0, 1 0 (0.5) : 1', '0 0, 1 0 (0.5) : 1', 'has no premise', '0 0, 1 0'),
    ('-2 0, 1 0 (0.5) : 1', '-2 0, -1 0 (0.5) : 1', 'negated outputs are not defined', '-1 0'),
    ("OrMethod='probor'", "OrMethod='my_or'", "OrMethod='my_or' is not supp",
     'OrMethod'),
    ('NumRules=3', 'NumRules=4', 'NumRules=4 but 3 rule lines', 'NumRules'),
    ('NumInputs=2', 'NumInputs=3', r'\[Input3\] is missing', 'NumInputs'),
    ('[Input2]', '[Input9]', r'\[Input2\] is missing', 'NumInputs'),
    ("AndMethod='prod'", "AndMethod='max'", "AndMethod='max' is not supported", 'AndMethod'),
    ("Name='plant'", 'Name=plant', 'quoted string', 'Name=plant'),
    ('[Rules]', '[Rules]\n[Rules]', r'duplicate section \[Rules\]', '[Rules]'),
])
def test_malformed_fis_reports_the_line(old, new, message, fragment):
    text = replace_line(MATLAB_FIS, old, new)
    with pytest.raises(FisFormatError, match=message) as error:
        parse_fis(text, 'plant.fis')
    lines = [n for n, line in enumerate(text.splitlines(), 1) if fragment in line]
    assert lines
    assert any(str(error.value).startswith(f'plant.fis:{n}: ') for n in lines), error.value


def test_text_before_first_section():
    with pytest.raises(FisFormatError, match='plant.fis:1: text before the first'):
        parse_fis('Name=x\n' + MATLAB_FIS, 'plant.fis')


@pytest.mark.parametrize(('mutate', 'message'), [
    (lambda d: d.pop('inputs'), "missing 'inputs'"),
    (lambda d: d['inputs'][0]['mfs'][0].pop('params'), r"inputs\[0\].mfs\[0\]: missing 'params'"),
    (lambda d: d['inputs'][0]['mfs'][0].update(params=['a', 1]), 'expected a number'),
    (lambda d: d['inputs'][0]['mfs'][0].update(type='bell'), 'unknown type'),
    (lambda d: d['rules'][0]['if'][0].update(mf='huge'), r"rules\[0\]: unknown set 'huge'"),
    (lambda d: d['rules'][0]['then'].update(w='one'), "unknown output 'w'"),
    (lambda d: d.update(type='hybrid'), "type must be 'mamdani' or 'sugeno'"),
])
def test_malformed_yaml_names_the_key(mutate, message):
    import yaml

    data = yaml.safe_load(format_yaml(parse_fis(MATLAB_FIS)))
    mutate(data)
    with pytest.raises(FisFormatError, match=message):
        parse_yaml(yaml.safe_dump(data), 'plant.yaml')


def test_shipped_eha_system_meets_the_fit_targets():
    """Thesis 5.7-5.8 and Figs. 5.13/5.14; targets in config/README.md."""
    system = load_system(CONFIG / 'eha_fuzzy.fis')
    assert [mf.name for mf in system.inputs[0].mfs] == ['large', 'medium', 'small', 'verysmall']
    assert [fn.params[0] for fn in system.outputs[0].mfs] == [585, 750, 1000, 1250]
    assert [(r.antecedent[0].mf, r.consequent[0]) for r in system.rules] == [
        (0, 0), (1, 1), (2, 2), (3, 3)]
    assert (system.and_method, system.defuzz_method) == ('min', 'wtaver')
    kp = system.scalar()
    assert abs(kp(0.0) - 1250) <= 1
    assert abs(kp(57.4e-6) - 1060) <= 10
    large = np.linspace(1e-3, 0.12, 100001)
    assert np.max(np.abs(system.evaluate_array([large]) - 585)) <= 5
    small, medium = system.inputs[0].mfs[2], system.inputs[0].mfs[1]
    x = np.linspace(50e-6, 300e-6, 250001)
    crossing = x[np.argmin(np.abs(small(x) - medium(x)))]
    assert abs(crossing - 150e-6) <= 5e-6
    grid = np.linspace(0.0, 2e-3, 2000001)
    curve = system.evaluate_array([grid])
    assert np.all(np.diff(curve) <= 4 * np.spacing(1250.0))  # rounding noise only
    assert curve.min() >= 585 - 1e-9 and curve.max() <= 1250
    slope = np.abs(np.diff(curve)) / np.diff(grid)
    assert slope.max() < 1250 / 50e-6


def test_mamdani_yaml_and_fis_round_trip_with_negated_consequent(tmp_path):
    text = MAMDANI_FIS
    system = parse_fis(text, 'tip.fis')
    assert isinstance(system, MamdaniSystem)
    assert system.rules[1].negated_outputs == (0,)
    assert parse_yaml(format_yaml(system)) == system
    assert parse_fis(format_fis(system)) == system
    assert '2 0, -2 (0.5) : 1' in format_fis(system)
    save_system(system, tmp_path / 'tip.yaml')
    assert load_system(tmp_path / 'tip.yaml') == system


MAMDANI_FIS = """\
[System]
Name='tip'
Type='mamdani'
NumInputs=2
NumOutputs=1
NumRules=2
AndMethod='prod'
OrMethod='probor'
ImpMethod='prod'
AggMethod='sum'
DefuzzMethod='bisector'

[Input1]
Name='service'
Range=[0 10]
NumMFs=2
MF1='poor':'zmf',[0 5]
MF2='good':'smf',[5 10]

[Input2]
Name='food'
Range=[0 10]
NumMFs=1
MF1='ok':'pimf',[0 3 7 10]

[Output1]
Name='tip'
Range=[0 30]
NumMFs=2
MF1='cheap':'gbellmf',[5 2 5]
MF2='generous':'dsigmf',[1 15 1 28]

[Rules]
1 -1, 1 (1) : 2
2 0, -2 (0.5) : 1
"""


def test_octave_hedges_are_read_written_and_evaluated():
    text = replace_line(MATLAB_FIS, '-2 0, 1 0 (0.5) : 1', '-2.3 0, 1 0 (0.5) : 1')
    system = parse_fis(text, 'hedged.fis')
    term = system.rules[[i for i, r in enumerate(system.rules)
                         if r.antecedent[0].hedge][0]].antecedent[0]
    assert (term.mf, term.negated, term.hedge) == (1, True, 3.0)  # not extremely set 2
    assert parse_fis(format_fis(system)) == system
    assert parse_yaml(format_yaml(system)) == system
    assert '-2.30 ' in format_fis(system)
    plain = parse_fis(MATLAB_FIS)
    x = [0.5 * (lo + hi) + 0.3 for lo, hi in (v.range for v in plain.inputs)]
    mu = plain.inputs[term.input].mfs[term.mf].scalar()(x[term.input])
    rule = next(r for r in system.rules if r.antecedent[0].hedge)
    strengths = dict(zip(system.rules, system.firing_strengths(x), strict=True))
    assert strengths[rule] == pytest.approx((1 - mu ** 3) * rule.weight, rel=1e-12)
