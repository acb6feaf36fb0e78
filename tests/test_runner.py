"""The runner: memory estimate against sizes counted by hand, refusal line, compile options
of its programs, history joins, resume of older checkpoints."""

import functools
import json
import os
import subprocess
import sys
import types
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evoloco import chunks, creature, environ, memory, physics, programs, rundir, runner
from evoloco import config as cfg

N = 1 << 18  # float32: 1 MiB per array


def _engine(impl: str) -> physics.Engine:
    return physics.prepare(creature.QuadrupedSpec(), physics.Settings(impl=impl))


def test_program_bytes_counts_arguments_outputs_and_donations():
    x = jax.ShapeDtypeStruct((N,), jnp.float32)
    two = jax.jit(lambda a, b: (a * 2.0, a + b)).lower(x, x).compile()
    assert memory.program_bytes(two) >= 4 * 4 * N  # two inputs, two outputs
    donated = jax.jit(lambda a: a * 2.0, donate_argnums=0).lower(x).compile()
    assert 4 * N <= memory.program_bytes(donated) < 2 * 4 * N  # the output reuses the input


def test_memory_limit_is_parsed_and_validated_in_config():
    def limit(text):
        return environ.environment({"EVOLOCO_MEMORY_LIMIT": text}).EVOLOCO_MEMORY_LIMIT

    assert limit("8G") == 8 * 2**30
    assert limit("512MiB") == 512 * 2**20
    assert limit("1e9") == 10**9
    for bad in ("lots", "inf", "-5G", "0", "nan", "1e300", "0.5"):
        with pytest.raises(cfg.ConfigError, match="EVOLOCO_MEMORY_LIMIT must be"):
            limit(bad)


def test_available_memory_is_capped_by_the_limit(monkeypatch):
    free, _ = memory.available_memory()
    assert free is None or free > 0
    monkeypatch.setenv("EVOLOCO_MEMORY_LIMIT", "3M")
    assert memory.available_memory() == (3 * 2**20, "allowed by EVOLOCO_MEMORY_LIMIT")


def test_check_memory_refuses_in_one_line(monkeypatch):
    x = jax.ShapeDtypeStruct((N,), jnp.float32)
    compiled = {"generation 0": jax.jit(functools.partial(jnp.multiply, 2.0)).lower(x).compile()}
    config = types.SimpleNamespace(
        evolution=types.SimpleNamespace(population=30, num_hidden=15),
        study=types.SimpleNamespace(seeds=(0, 1), architectures=("NNType0",), algorithms=("pde",)),
    )
    monkeypatch.setenv("EVOLOCO_MEMORY_LIMIT", "64M")
    memory.check_memory(compiled, config, 128)  # 2 MiB fits
    monkeypatch.setenv("EVOLOCO_MEMORY_LIMIT", "1M")
    with pytest.raises(runner.RunError) as err:
        memory.check_memory(compiled, config, 128)
    line = str(err.value)
    assert "\n" not in line and "needs 2.0 MiB of memory (generation 0)" in line
    assert "1.0 MiB is allowed by EVOLOCO_MEMORY_LIMIT" in line
    assert "run.max_batch, now 128 at once" in line and "population 30 x 2 experiments" in line
    assert np.isfinite(memory.program_bytes(compiled["generation 0"]))


def test_cpu_compile_level_follows_the_work(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    jax_engine, c_engine = (_engine(impl) for impl in ("jax", "c"))
    brief = programs.cpu_options(programs.BRIEF_WORK, jax_engine)
    long = programs.cpu_options(10**9, jax_engine)
    assert brief == {"xla_backend_optimization_level": 0}
    assert long == {"xla_backend_optimization_level": 1}
    assert programs.cpu_options(10**9, c_engine) == brief  # XLA compiles no physics there
    x = jnp.linspace(0.0, 1.0, 64)
    for options in (brief, long):  # XLA knows the option: a wrong name would raise here
        out = jax.jit(jnp.sin).lower(x).compile(options)(x)
        np.testing.assert_allclose(out, np.sin(np.linspace(0.0, 1.0, 64)), rtol=1e-6)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=3")
    assert programs.cpu_options(1, jax_engine) is None  # the user's level wins


def test_history_resumed_from_an_older_checkpoint_gets_nan_for_new_fields():
    # a checkpoint written before a History field existed (issue 23's rate shares): its
    # generations read NaN in that field, the others join as they are
    older = {"generation": np.array([1, 2]), "best_distance": np.ones((2, 1, 1, 1), np.float32)}
    newer = {
        "generation": np.array([3]),
        "best_distance": np.full((1, 1, 1, 1), 2.0, np.float32),
        "low_eta": np.full((1, 1, 1, 1), 0.25, np.float32),
    }
    joined = chunks._join((older, newer))
    np.testing.assert_array_equal(joined["generation"], [1, 2, 3])
    np.testing.assert_array_equal(joined["best_distance"].ravel(), [1.0, 1.0, 2.0])
    np.testing.assert_array_equal(joined["low_eta"].ravel(), [np.nan, np.nan, 0.25])


class _TinyState(NamedTuple):
    generation: jax.Array


def _format_1_checkpoint(path, config):
    """A checkpoint as evoloco wrote it before issue 23 (format 1) for `config`."""
    rundir.save_checkpoint(path, _TinyState(np.int32(0)), {}, config)
    files = rundir.read_npz(path)
    meta = json.loads(str(files["meta"]))
    files["meta"] = np.array(json.dumps({**meta, "format": 1}))
    rundir.write_npz(path, **files)


def test_format_1_checkpoint_resumes_only_where_its_rate_rule_is_named(tmp_path):
    # before issue 23 the default repair was clip: a study relying on the default must not go
    # on under the new one; one that names its rule resumes
    default = cfg.load_config("quick")
    _format_1_checkpoint(tmp_path / "a.npz", default)
    with pytest.raises(rundir.RunDirError, match="default rate rule of spann changed"):
        rundir.load_checkpoint(tmp_path / "a.npz", _TinyState(np.int32(0)), default)
    named = cfg.load_config("quick", ["algorithms.spann.repair=clip"])
    _format_1_checkpoint(tmp_path / "b.npz", named)
    state, _ = rundir.load_checkpoint(tmp_path / "b.npz", _TinyState(np.int32(0)), named)
    assert int(state.generation) == 0


def test_compile_lines_say_what_the_compile_cache_did(tmp_path):
    # a fresh process with an empty persistent cache: the first compile is kept, the second
    # (in-memory caches cleared, beside a new program) comes from it; a program that calls the
    # host is never kept
    code = """
import jax, jax.numpy as jnp, numpy as np
from evoloco import logs, programs
logs.to_stderr()  # the library's lines on stderr, as the evoloco command prints them
jax.config.update("jax_compilation_cache_dir", {cache!r})
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
f = jax.jit(lambda x: jnp.sin(x) * 2)
x = jnp.ones(8)
programs.compile_program("f", "8", lambda: f.lower(x))
jax.clear_caches()
g = jax.jit(lambda x: jnp.cos(x) + 1)
# at once, on two threads: each line tells its own program's cache events
programs.compile_programs([programs.Program("f", "8", lambda: f.lower(x)),
                           programs.Program("g", "8", lambda: g.lower(x))])
host = jax.jit(lambda x: jax.pure_callback(np.cos, x, x))
programs.compile_program("host", "8", lambda: host.lower(x), calls_host=True)
""".format(cache=str(tmp_path / "jax"))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("evoloco: compiled ")]
    kept = f"kept in the compile cache {tmp_path / 'jax'} for next time"
    assert lines[0].startswith("evoloco: compiled f in") and lines[0].endswith(kept), lines
    line = {ln.split()[2]: ln for ln in lines[1:3]}
    assert set(line) == {"f", "g"}, lines  # whole lines, though two threads finished at once
    assert line["f"].endswith(", from the compile cache") and line["g"].endswith(kept), lines
    assert lines[3].endswith(programs.HOST_NOTE), lines


def test_a_resume_under_other_physics_libraries_is_refused_and_a_patch_is_warned_of():
    here = runner.versions()
    assert here["mujoco"] and here["mujoco-mjx"]
    major, minor, patch = (here["mujoco"].split(".") + ["0", "0"])[:3]
    jax_engine, c_engine = (_engine(impl) for impl in ("jax", "c"))
    assert runner.check_physics_versions(here, jax_engine) == []
    assert runner.check_physics_versions({}, jax_engine) == []  # an older run: nothing recorded
    other_minor = {**here, "mujoco": f"{major}.{int(minor) + 1}.{patch}"}
    with pytest.raises(runner.RunError, match=r"physics \(c\) was made with mujoco .* resume it"):
        runner.check_physics_versions(other_minor, c_engine)
    other_patch = {**here, "mujoco-mjx": f"{here['mujoco-mjx']}.1"}
    assert runner.check_physics_versions(other_patch, c_engine) == []  # C does not use MJX
    (warning,) = runner.check_physics_versions(other_patch, jax_engine)
    assert "mujoco-mjx was" in warning and "(a patch)" in warning
