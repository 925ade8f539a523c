"""Bad inputs of the campaign commands: one clear line, a non-zero exit, nothing written.

Each command runs as a user runs it (``main(argv)``); its stderr must be one line (after
argparse's usage, for argparse's own refusals) with no traceback.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from eha_sim.batch.runner import CONTROLLERS
from eha_sim.campaign import calibrate, experiment, fidelity_check, identify
from eha_sim.campaign.scenarios import default_scenarios_path

STEP = {'title': 'a user step', 'controllers': ['fuzzy'], 'start_position': 0.01,
        'reference': {'kind': 'step', 'amplitude': 1e-3, 'delay': 0.1}, 'duration': 0.3,
        'metrics': {'kind': 'step', 'window': 0.1}}
BLOW = {'kind': 'force_pulse', 'start': 0.2, 'duration': 0.01, 'force': 40.0}


def one_error_line(capsys: pytest.CaptureFixture) -> str:
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def scenarios_file(tmp_path: Path, **changes: object) -> Path:
    """A scenarios file of one step scenario ``mine`` with ``changes`` to its entry."""
    entry = {**STEP, **changes}
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump({'scenarios': {'mine': entry}}))
    return path


def run_experiment(tmp_path: Path, *argv: str) -> int:
    return experiment.main([*argv, '--no-live', '--jobs', '1', '--out', str(tmp_path / 'out')])


def test_a_yaml_syntax_error_names_file_line_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    text = default_scenarios_path().read_text().splitlines()
    line = next(i for i, x in enumerate(text) if x.strip().startswith('reference:'))
    text[line] = text[line].replace('}', '')  # an unclosed flow mapping, as a typo leaves
    path = tmp_path / 'broken.yaml'
    path.write_text('\n'.join(text))
    assert run_experiment(tmp_path, '--scenarios', str(path)) == 2
    message = one_error_line(capsys)
    assert message.startswith(f'experiment: {path} is not valid YAML (line ')
    assert ', column ' in message
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize(('changes', 'expected'), [
    ({'disturbances': [{k: v for k, v in BLOW.items() if k != 'duration'}]},
     "scenario 'mine': disturbance 1: duration missing"),
    ({'disturbances': [BLOW, {**BLOW, 'force': 'strong'}]},
     "scenario 'mine': disturbance 2: force must be a finite number, got 'strong'"),
    ({'disturbances': [{**BLOW, 'duraton': 0.01}]},
     "scenario 'mine': disturbance 1: unknown key(s) duraton"),
    ({'disturbances': [{**BLOW, 'duration': -0.01}]}, 'duration > 0 s'),
    ({'disturbances': BLOW}, "scenario 'mine': disturbances must be a list"),
    ({'reference': {'kind': 'step', 'amplitud': 1e-3}}, "scenario 'mine': reference"),
    ({'reference': 'step'}, "scenario 'mine': reference must be a mapping"),
    ({'load': {'sprung': True}}, "scenario 'mine': unknown load keys ['sprung']"),
    ({'metrics': 'step'}, "scenario 'mine': metrics must be a mapping"),
    ({'duration': 'long'}, "scenario 'mine': duration must be a number"),
    ({'plant': {'mas': 1.0}}, "scenario 'mine': bad plant override"),
    ({'controllers': ['fuzy']}, "scenario 'mine': unknown controller 'fuzy'"),
    ({'controller_variants': {'proportional': [{'kp': 1.0}]}},
     "scenario 'mine': controller_variants: 'proportional' is not one of the scenario's"),
    ({'controller_variants': {'fuzzy': {'motor_speed_threshold': 0.0}}},
     "scenario 'mine': controller_variants: fuzzy must be a list of parameter mappings"),
    ({'controller_variants': {'fuzzy': [{}]}},
     "scenario 'mine': controller_variants: fuzzy must be a list of parameter mappings"),
    ({'controller_variants': [{'motor_speed_threshold': 0.0}]},
     "scenario 'mine': controller_variants must be a mapping"),
])
def test_a_malformed_scenario_is_refused_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture, changes: dict, expected: str
) -> None:
    path = scenarios_file(tmp_path, **changes)
    assert run_experiment(tmp_path, '--scenarios', str(path), '--scenario', 'mine') == 2
    message = one_error_line(capsys)
    assert message.startswith(f'experiment: {path}: ')
    assert expected in message
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize(('config', 'expected'), [
    ('mass: [1.0\n', 'not valid YAML (line 2, column 1'),
    ('mas: 1.0\n', 'unknown plant parameter(s): mas'),
    ('mass: -1.0\n', 'mass must be positive'),
    ('- mass\n', 'plant parameters must be a mapping'),
    (None, 'No such file or directory'),
])
def test_a_bad_plant_config_is_one_line_before_any_worker_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture, config: str | None, expected: str
) -> None:
    path = tmp_path / 'plant.yaml'
    if config is not None:
        path.write_text(config)
    assert run_experiment(tmp_path, '--scenario', 'step_1cm', '--plant-config',
                          str(path)) == 2
    message = one_error_line(capsys)
    assert message.startswith(f'experiment: --plant-config {path}')
    assert expected in message
    assert not (tmp_path / 'out').exists()
    for command, argv in ((fidelity_check, ['--plant-config', str(path)]),
                          (identify, ['--plant-config', str(path), '--quick']),
                          (calibrate, ['--start', str(path)])):
        assert command.main(argv) == 2
        message = one_error_line(capsys)
        assert message.count(str(path)) == 1 and expected in message, message


def test_a_plant_config_that_a_scenario_cannot_start_on_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    path = tmp_path / 'short.yaml'
    path.write_text('stroke: 0.005\nvolume: 1.0e-3\n')  # step_1cm starts at 1 cm
    assert run_experiment(tmp_path, '--scenario', 'step_1cm', '--plant-config',
                          str(path)) == 2
    assert 'initial_position must lie in [0, stroke=0.005]' in one_error_line(capsys)
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize(('argv', 'expected'), [
    (['--controller', 'bogus'],
     f"--controller: unknown 'bogus' (known: {', '.join(CONTROLLERS)})"),
    (['--scenario', 'step_1cm', '--controller', 'nonlinear_pi'],
     'no run selected: no scenario of step_1cm runs controller nonlinear_pi'),
    (['--scenario', 'nope'], "unknown scenario 'nope'"),
    (['--scenario', 'step_1cm', '--live', 'paper_hammer'],
     '--live paper_hammer: hammer and open-loop scenarios run in batch only'),
])
def test_a_selection_that_runs_nothing_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture, argv: list[str], expected: str
) -> None:
    out = tmp_path / 'out'
    assert experiment.main([*argv, '--jobs', '1', '--out', str(out)]) == 2
    assert expected in one_error_line(capsys)
    assert not out.exists()


def test_report_only_needs_a_campaign_with_bags(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    missing = tmp_path / 'nonexistent'
    assert experiment.main(['--report-only', str(missing)]) == 2
    assert one_error_line(capsys) == (
        f'experiment: --report-only {missing}: no such campaign directory')
    assert not missing.exists()
    empty = tmp_path / 'empty'
    (empty / 'bags').mkdir(parents=True)
    assert experiment.main(['--report-only', str(empty)]) == 2
    assert 'no bags under' in one_error_line(capsys)
    assert not (empty / 'report').exists()
