"""Tests of the experiment command's argument checks (the campaign itself: test_report)."""

import pytest

from eha_sim.campaign.experiment import main
from eha_sim.campaign.pool import default_jobs, process_pool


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
