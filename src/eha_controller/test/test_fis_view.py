from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from eha_controller.fis import config_path, format_fis, load_system
from eha_controller.fis_view import main

TWO_INPUT_FIS = """\
[System]
Name='plant'
Type='sugeno'
NumInputs=2
NumOutputs=2
NumRules=2
AndMethod='prod'
OrMethod='probor'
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
NumMFs=1
MF1='pos':'gbellmf',[0.5 2 1]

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
1 1, 2 1 (1) : 1
2 -1, 1 0 (0.5) : 2
"""


def check_png(path):
    assert path.is_file()
    assert path.stat().st_size > 5000
    image = imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 400
    # Drawn content, not a blank canvas.
    assert np.std(image[..., :3]) > 0.05


def test_default_system_figures(tmp_path, capsys):
    assert main(['--out', str(tmp_path)]) == 0
    for kind in ('inputs', 'outputs', 'surface'):
        check_png(tmp_path / f'eha_fuzzy_{kind}.png')
    assert 'wrote' in capsys.readouterr().out


def test_eval_prints_gain_and_rule_firing(tmp_path, capsys):
    assert main(['--eval', '57.4e-6']) == 0
    lines = capsys.readouterr().out.splitlines()
    system = load_system(config_path())
    kp = float(lines[0].removeprefix('Kp='))
    assert lines[0].startswith('Kp=')
    assert abs(kp - 1060) <= 10
    assert kp == pytest.approx(system.scalar()(57.4e-6), rel=1e-6)
    strengths = system.firing_strengths((57.4e-6,))
    assert len(lines) == 1 + len(strengths)
    assert lines[3].startswith('rule 3: if error is small then Kp is high: firing=')
    for line, w in zip(lines[1:], strengths, strict=True):
        assert float(line.rsplit('=', 1)[1]) == pytest.approx(w, rel=1e-5)
    assert not list(tmp_path.iterdir())


def test_two_input_system_with_rule_viewer(tmp_path, capsys):
    fis = tmp_path / 'plant.fis'
    fis.write_text(TWO_INPUT_FIS)
    assert main([str(fis), '--out', str(tmp_path / 'png'), '--eval', '3,0.2']) == 0
    out = capsys.readouterr().out
    system = load_system(fis)
    u, v = system.evaluate((3.0, 0.2))
    assert f'u={u:.9g}' in out and f'v={v:.9g}' in out
    for kind in ('inputs', 'outputs', 'surface', 'rules'):
        check_png(tmp_path / 'png' / f'plant_{kind}.png')


def test_bad_input(tmp_path, capsys):
    assert main([str(tmp_path / 'none.fis')]) == 1
    assert 'fis_view: error' in capsys.readouterr().err
    bad = tmp_path / 'bad.fis'
    bad.write_text(format_fis(load_system(config_path())).replace('NumMFs=4', 'NumMFs=5', 1))
    assert main([str(bad)]) == 1
    assert 'bad.fis:' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['--eval', '1,2'])


DATA = Path(__file__).parent / 'data' / 'fis'


def test_mamdani_system_figures_and_rule_viewer(tmp_path, capsys):
    fis = DATA / 'fuzzylogic_jl' / 'tipper.fis'
    assert main([str(fis), '--out', str(tmp_path), '--eval', '2,1']) == 0
    out = capsys.readouterr().out
    assert 'tip=7.0168' in out  # MATLAB's documented evalfis output, 7.0169
    assert 'rule 2: if service is good then tip is average: firing=' in out
    for kind in ('inputs', 'outputs', 'surface', 'rules'):
        check_png(tmp_path / f'tipper_{kind}.png')


@pytest.mark.parametrize('name', ['octave/heart_disease_risk.fis', 'fuzzylite/shower.fis',
                                  'fuzzylite/sltbu_fl.fis', 'fuzzylite/slcpp1.fis',
                                  'fuzzylite/AllTerms.fis', 'fuzzylite/investment_portfolio.fis',
                                  'octave/sugeno_tip_calculator.fis'])
def test_public_systems_are_drawn(tmp_path, capsys, name):
    assert main([str(DATA / name), '--out', str(tmp_path)]) == 0
    written = [line.removeprefix('wrote ') for line in capsys.readouterr().out.splitlines()]
    assert len(written) == 3
    for path in written:
        check_png(Path(path))


def one_error_line(capsys) -> str:
    """Return stderr's error line (after argparse's usage), checked to be the only one."""
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    errors = [line for line in err.splitlines() if 'error' in line]
    assert len(errors) == 1, err
    assert not [line for line in err.splitlines() if not line.startswith(('usage', ' '))
                and line not in errors], err
    return errors[0]


def test_out_pointing_at_a_file_is_one_line(tmp_path, capsys):
    existing = tmp_path / 'figure.png'
    existing.write_bytes(b'not a directory')
    assert main(['--out', str(existing)]) == 2
    assert one_error_line(capsys) == f'fis_view: error: --out {existing}: not a directory'
    assert existing.read_bytes() == b'not a directory'
    assert main(['--out', str(existing / 'below')]) == 2
    assert 'not a directory' in one_error_line(capsys)


@pytest.mark.parametrize(('value', 'message'), [
    ('nan', 'inputs must be finite numbers'),
    ('inf', 'inputs must be finite numbers'),
    ('-inf', 'inputs must be finite numbers'),
    ('1e-3,x', 'not a list of numbers'),
    ('1', 'outside its range [0, 0.12]'),  # 1 m of error: the stroke is 0.12 m
    ('-1e-6', 'outside its range [0, 0.12]'),  # the system reads the error's magnitude
])
def test_eval_refuses_non_finite_and_out_of_range_inputs(capsys, value, message):
    with pytest.raises(SystemExit) as exited:
        main([f'--eval={value}'])
    assert exited.value.code == 2
    assert message in one_error_line(capsys)
    assert 'Kp=' not in capsys.readouterr().out


def test_eval_at_the_ends_of_the_range_is_accepted(capsys):
    system = load_system(config_path())
    low, high = system.inputs[0].range
    for value in (low, high):
        assert main(['--eval', repr(value)]) == 0
        kp = float(capsys.readouterr().out.splitlines()[0].removeprefix('Kp='))
        assert kp == pytest.approx(system.scalar()(value), rel=1e-6)


def test_function_outputs_are_drawn(tmp_path, capsys):
    text = (DATA / 'fuzzylite' / 'tippersg.fis').read_text()
    text = text.replace("'linear',[0.000 0.000 5.000]", "'function',[sin(service) + food/2]")
    assert "'function'" in text
    path = tmp_path / 'function.fis'
    path.write_text(text)
    assert main([str(path), '--out', str(tmp_path), '--eval', '5,5']) == 0
    out = capsys.readouterr().out
    assert f'tip={load_system(path).evaluate((5.0, 5.0))[0]:.9g}' in out
    written = [line.removeprefix('wrote ') for line in out.splitlines()
               if line.startswith('wrote ')]
    assert len(written) == 4, out
    for png in written:
        check_png(Path(png))
