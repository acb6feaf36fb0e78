"""The golden resume (issue 35): a tiny thesis study stopped midway by the code of an earlier
commit (tests/golden/make_golden.py, run once), resumed by today's code, must end in the bits of
the same study run unbroken by that earlier code. It guards the thesis run
(benchmarks/results/thesis_c/), which goes on over many commits: a change that fails it would
change that run's numbers (restart the run instead, and say why in benchmarks/NOTES.md)."""

import os
import shutil

import numpy as np
import pytest

from evoloco import rundir
from tests.cli_process import evoloco
from tests.golden.make_golden import FLAGS, STOP_AFTER, STOPPED, UNBROKEN


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    run = tmp_path_factory.mktemp("golden") / "run"
    shutil.copytree(STOPPED, run)
    # the thesis run's environment: no EVOLOCO_* and no XLA_FLAGS, so that the runner, not the
    # suite's level 0 (conftest.py), chooses each program's compile level, as it does in the run
    env = {k: v for k, v in os.environ.items() if not k.startswith("EVOLOCO_") and k != "XLA_FLAGS"}
    done = evoloco(
        ["study", "--resume", run, "--set", "run.stop_after=null", *FLAGS], env, run.parent
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return run


def test_the_fixture_is_a_run_stopped_midway():
    assert rundir.checkpoint_generation(STOPPED / "checkpoint.npz") == STOP_AFTER
    total = len(np.load(UNBROKEN / "history.npz")["generation"])
    assert 0 < STOP_AFTER < total


@pytest.mark.parametrize("name", ["history.npz", "best_genomes.npz"])
def test_resumed_by_todays_code_gives_the_unbroken_runs_bits(resumed, name):
    got, want = np.load(resumed / name), np.load(UNBROKEN / name)
    assert sorted(got.files) == sorted(want.files)
    for field in want.files:
        a, b = got[field], want[field]
        assert a.dtype == b.dtype and a.shape == b.shape, field
        # bit for bit: the same bytes, NaN payloads included
        assert a.tobytes() == b.tobytes(), field
