"""Tests of ``--scheduler``: campaigns on a Dask cluster give what the local processes give."""

from __future__ import annotations

import json
import socket
import sys
from dataclasses import replace
from pathlib import Path

import distributed
import pytest
import yaml

from eha_sim.campaign import pool as pool_module
from eha_sim.campaign.calibrate import main as calibrate_main
from eha_sim.campaign.experiment import main as experiment_main
from eha_sim.campaign.fidelity import simulate_runs
from eha_sim.campaign.fidelity_check import main as fidelity_check_main
from eha_sim.campaign.pool import process_pool
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import default_parameters

STEP = {'title': 'a short 100 um step', 'controllers': ['switched_gain', 'fuzzy'],
        'start_position': 0.01, 'reference': {'kind': 'step', 'amplitude': 1e-4, 'delay': 0.1},
        'duration': 1.0, 'metrics': {'kind': 'step', 'window': 0.3}}


@pytest.fixture(scope='module')
def scheduler() -> str:
    """The address of a two-worker Dask cluster on this machine (loopback only)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def _closed_port() -> str:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return f'tcp://127.0.0.1:{s.getsockname()[1]}'


def test_a_campaign_on_the_cluster_gives_the_results_of_the_local_processes(
        scheduler: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenarios = tmp_path / 'short.yaml'
    scenarios.write_text(yaml.safe_dump({'scenarios': {'short_step': STEP}}))
    common = ['--scenarios', str(scenarios), '--runs', '2', '--no-live']
    assert experiment_main([*common, '--jobs', '1', '--out', str(tmp_path / 'here')]) == 0
    assert experiment_main([*common, '--scheduler', scheduler,
                            '--out', str(tmp_path / 'cluster')]) == 0
    out = capsys.readouterr().out
    assert f'(batch runs on the Dask cluster at {scheduler})' in out
    assert out.count('short_step/') == 8  # a progress line per run, in each campaign
    here, cluster = (json.loads((tmp_path / d / 'report' / 'results.json').read_text())
                     for d in ('here', 'cluster'))
    assert cluster == here
    assert sorted(p.name for p in (tmp_path / 'cluster' / 'bags' / 'short_step').iterdir()) \
        == ['fuzzy', 'switched_gain']
    bags = sorted((tmp_path / 'cluster' / 'bags').glob('*/*/run*'))
    assert len(bags) == 4 and all((b / f'{b.name}.mcap').is_file() for b in bags)


def test_the_fidelity_runs_on_the_cluster_are_measured_as_here(scheduler: str) -> None:
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    here = simulate_runs(default_parameters(), [1, 2], log=None, scenarios={'step_1cm': short})
    with process_pool(1, scheduler) as executor:
        cluster = simulate_runs(default_parameters(), [1, 2], executor, log=None,
                                scenarios={'step_1cm': short})
    def measured(runs: list) -> str:  # NaN (never settled) equals itself here
        return json.dumps([(r.controller, r.seed, r.values) for r in runs], sort_keys=True)

    assert measured(cluster) == measured(here)


@pytest.mark.parametrize('command', [experiment_main, fidelity_check_main, calibrate_main])
@pytest.mark.parametrize(('argv', 'message'), [
    (['--scheduler', 'localhost:8786'],
     "argument --scheduler: must be a Dask scheduler address tcp://HOST:PORT, got "
     "'localhost:8786'"),
    (['--scheduler', 'tcp://localhost:99999'], 'must be a Dask scheduler address'),
    (['--scheduler', 'tcp://127.0.0.1:8786', '--jobs', '2'],
     '--scheduler and --jobs exclude each other'),
])
def test_a_bad_scheduler_argument_is_refused_by_the_parser(command, argv, message, capsys,
                                                          tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exited:
        command([*argv, '--out', str(tmp_path / 'out')] if command is not fidelity_check_main
                else argv)
    assert exited.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_a_scheduler_that_does_not_answer_is_one_line_and_nothing_written(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    monkeypatch.setattr(pool_module, 'CONNECT_TIMEOUT_S', 1.0)
    address = _closed_port()
    out = tmp_path / 'campaign'
    assert experiment_main(['--scenario', 'step_1um', '--runs', '1', '--no-live',
                            '--scheduler', address, '--out', str(out)]) == 2
    assert fidelity_check_main(['--runs', '1', '--scheduler', address]) == 2
    err = capsys.readouterr().err.splitlines()
    assert [line.split(':', 1)[0] for line in err[-2:]] == ['experiment', 'fidelity_check']
    assert all(f'--scheduler {address}: no Dask scheduler answered within 1 s' in line
               for line in err[-2:])
    assert not out.exists()


def test_without_dask_the_scheduler_option_says_so(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture,
                                                   tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, 'distributed', None)  # import distributed fails
    assert calibrate_main(['--scheduler', 'tcp://127.0.0.1:8786',
                           '--out', str(tmp_path / 'fit.yaml')]) == 2
    (line,) = capsys.readouterr().err.splitlines()[-1:]
    assert line.startswith('calibrate: --scheduler needs dask.distributed')
    assert not (tmp_path / 'fit.yaml').exists()
