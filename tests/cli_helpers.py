"""What the tests of the `evoloco` command share (tests/test_cli.py, test_cli_runs.py): the tiny
settings, the environment of its subprocesses and the reference run (8 generations of 2
algorithms x 2 architectures x 2 seeds, population 8, 20 steps), made once per test file; the
other runs use the same shapes and chunk size, so they reuse its compiled program through JAX's
persistent compilation cache (EVOLOCO_TEST_CACHE to keep it between sessions)."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.cli_process import evoloco

# imageio starts ffmpeg with fork+exec, which JAX (imported here) warns about needlessly
MARKS = [
    pytest.mark.slow,  # the evoloco command as subprocesses
    pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning"),
]  # each CLI test file's pytestmark
GENERATIONS = 8
TINY = [
    "--set", "evolution.population=8",
    "--set", "evolution.steps=20",
    "--set", f"evolution.generations={GENERATIONS}",
    "--set", "study.seeds=[0,1]",
    "--set", "study.architectures=[NNType0,NNType3]",
    "--set", "study.algorithms=[spann,pde]",
    "--set", "run.chunk=2",
    "--set", "run.checkpoint_every=2",
]  # fmt: skip
ONE_EVALUATION = {"evaluations": 1, "aggregate": "mean"}  # the defaults: the thesis's
HISTORY_FIELDS = (
    "generation best_distance front_distance front_hidden mean_delta mean_eta bound_delta "
    "low_delta bound_eta low_eta num_survivors failed"
).split()


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = os.environ.get("EVOLOCO_TEST_CACHE") or str(tmp_path_factory.mktemp("jax_cache"))
    e = dict(os.environ)
    e.update(
        JAX_PLATFORMS="cpu",
        JAX_COMPILATION_CACHE_DIR=cache,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        PYTHONUNBUFFERED="1",
    )
    e.pop("MUJOCO_GL", None)
    return e


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


def ok(proc):
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def load_npz(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def tree_digest(path):
    """{relative path: sha256} of every file under path."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(path).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def reference(env, work):
    proc = evoloco(["evolve", *TINY, "--name", "ref"], env, work, umask=0o022)
    ok(proc)
    return work / "runs" / "ref", proc


def NO_GL(env):  # noqa: N802 - a constant's role
    """An environment without a usable OpenGL: GLFW with no display (an unknown MUJOCO_GL is
    refused before anything runs)."""
    e = dict(env, MUJOCO_GL="glfw")
    e.pop("DISPLAY", None)
    return e


def read_metrics(run):
    """metrics.jsonl line by line (pandas.read_json(path, lines=True) too, where installed)."""
    path = run / "metrics.jsonl"
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    try:
        import pandas
    except ImportError:
        return lines
    table = pandas.read_json(path, lines=True)
    assert list(table["generation"]) == [r["generation"] for r in lines]
    return lines
