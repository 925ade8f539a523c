"""Tests of the experiment command's argument checks and its live runs' command lines.

The campaign's bags and report: test_report.
"""

import json

import pytest
import yaml

from eha_sim.campaign.experiment import main
from eha_sim.campaign.fidelity import UNTHRESHOLDED_KEY
from eha_sim.campaign.pool import default_jobs, process_pool
from eha_sim.campaign.runs import live_command, plan
from eha_sim.campaign.scenarios import load_scenarios, run_scenario


@pytest.mark.parametrize(('argv', 'message'), [
    (['--jobs', '0'], 'argument --jobs: must be at least 1, got 0'),
    (['--jobs', '-2', '--report-only', 'runs/none'], 'argument --jobs: must be at least 1'),
    (['--runs', '0'], 'argument --runs: must be at least 1, got 0'),
])
def test_bad_counts_are_refused_with_a_message(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exited:
        main([*argv, '--out', str(tmp_path / 'campaign')])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'campaign').exists()


def test_default_jobs_is_two_processes_at_most():
    assert 1 <= default_jobs() <= 2


def test_process_pool_is_this_process_for_one_job_else_a_pool():
    with process_pool(1) as pool:
        assert pool is None
    with process_pool(2) as pool:
        assert pool.submit(abs, -3).result() == 3


def test_a_live_run_hands_its_scenario_to_the_graph_and_the_recorder(tmp_path):
    scenarios = load_scenarios()
    original = scenarios['step_1um']
    (task,) = plan(scenarios, ['step_1um'], ['fuzzy'], 1, tmp_path, live={'step_1um'})
    command = live_command(task, original, None)
    assert command[1:5] == ['-m', 'eha_sim.graph', '--controller', 'fuzzy']
    assert command[command.index('--record') + 1] == str(task.bag)
    ros_args = command[command.index('--ros-args') + 1:]
    assert ros_args[::2] == ['-p'] * (len(ros_args) // 2)
    params = dict(arg.split(':=', 1) for arg in ros_args[1::2])
    assert params['controller:reference'] == original.reference['kind']
    assert float(params['plant:initial_position']) == original.start_position
    # ROS reads a -p value as YAML: the recorder gets the JSON string, the bag its metadata,
    # and the report rebuilds the very scenario from it.
    metadata = json.loads(yaml.safe_load(params['recorder:metadata_json']))
    assert (metadata['mode'], metadata['seed'], metadata['controller']) == ('live', 1, 'fuzzy')
    rebuilt = run_scenario(metadata)
    assert (rebuilt.reference, rebuilt.duration, rebuilt.metrics, rebuilt.start_position,
            rebuilt.table) == (original.reference, original.duration, original.metrics,
                               original.start_position, original.table)


def test_a_controller_filter_never_leaves_out_the_open_loop_runs(tmp_path):
    scenarios = load_scenarios()
    tasks = plan(scenarios, ['drift_digital', 'step_1cm'], ['fuzzy'], 1, tmp_path)
    assert sorted((t.scenario, t.controller, t.parameters) for t in tasks) == [
        ('drift_digital', 'open_loop', ()), ('step_1cm', 'fuzzy', ()),
        ('step_1cm', 'fuzzy', (('motor_speed_threshold', 0.0),))]


def test_a_controller_variant_runs_beside_the_controller_in_its_own_directory(tmp_path):
    # Table 6.4's scenario runs the fuzzy controller without its 1 rpm threshold as well,
    # for the text's "too slow" claim; the variant's bags go beside the fuzzy ones.
    tasks = plan(load_scenarios(), ['step_10um'], ['fuzzy'], 2, tmp_path)
    assert sorted(str(t.bag.relative_to(tmp_path)) for t in tasks) == [
        'bags/step_10um/fuzzy/run01', 'bags/step_10um/fuzzy/run02',
        f'bags/step_10um/{UNTHRESHOLDED_KEY}/run01', f'bags/step_10um/{UNTHRESHOLDED_KEY}/run02']
    assert [t.seed for t in tasks] == [1, 2, 1, 2]


def test_a_scenarios_file_without_scenario_names_runs_every_scenario_of_it(tmp_path):
    step = {'title': 'a user step', 'controllers': ['proportional'], 'start_position': 0.01,
            'reference': {'kind': 'step', 'amplitude': 1e-4, 'delay': 0.1}, 'duration': 0.3,
            'metrics': {'kind': 'step', 'window': 0.1}}
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump({'scenarios': {'first': step, 'second': step}}))
    out = tmp_path / 'out'
    assert main(['--scenarios', str(path), '--runs', '1', '--jobs', '1', '--out', str(out)]) == 0
    assert sorted(p.name for p in (out / 'bags').iterdir()) == ['first', 'second']
    assert not (out / 'live').exists()
    # --full runs every scenario of a given file (with a thesis table or not), 10 runs each
    full = tmp_path / 'full'
    path.write_text(yaml.safe_dump({'scenarios': {'first': step, 'table': {**step,
                                                                           'table': '6.4'}}}))
    assert main(['--scenarios', str(path), '--full', '--no-live', '--jobs', '2',
                 '--out', str(full)]) == 0
    assert {p.parent.name: len(list(p.iterdir())) for p in full.glob('bags/*/*')} == {
        'first': 10, 'table': 10}


def test_a_campaign_into_an_out_that_holds_its_bag_is_refused_before_it_runs(
        capsys, tmp_path) -> None:
    # Its bags are written here, whichever pool ran them: an existing one is said at once.
    bag = tmp_path / 'bags' / 'step_1um' / 'fuzzy' / 'run01'
    bag.mkdir(parents=True)
    assert main(['--scenario', 'step_1um', '--controller', 'fuzzy', '--runs', '1',
                 '--no-live', '--out', str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        f'experiment: --out {tmp_path}: {bag} exists (a bag is never overwritten)')
    assert not (tmp_path / 'campaign.json').exists()
