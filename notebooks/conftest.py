"""The test suite executes every notebook here (nbmake) at its `ci` size. While a notebook runs,
its kernel's environment has (unless already set):
  - EVOLOCO_NOTEBOOK_SIZE=ci, read by each notebook's parameter cell;
  - one JAX compilation cache for the notebooks of one test process (an xdist worker), so a
    program that several of them run (quickstart's study is the population sweep's smallest)
    compiles once where they share a worker;
  - at the ci size, XLA's CPU backend at optimisation level 0: these programs run for seconds and
    compile for tens of seconds, and level 0 compiles faster.
The refresh command of the README sets EVOLOCO_NOTEBOOK_SIZE=small (default XLA flags).
"""

import os
import shutil
import tempfile

import pytest

_cache: list[str] = []


def _notebook_env() -> dict[str, str]:
    size = os.environ.get("EVOLOCO_NOTEBOOK_SIZE", "ci")
    env = {"EVOLOCO_NOTEBOOK_SIZE": size}
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        if not _cache:
            _cache.append(tempfile.mkdtemp(prefix="evoloco-notebooks-jax-"))
        env["JAX_COMPILATION_CACHE_DIR"] = _cache[0]
    if size == "ci":
        flags = os.environ.get("XLA_FLAGS", "")
        env["XLA_FLAGS"] = f"{flags} --xla_backend_optimization_level=0".strip()
    return env


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    saved = dict(os.environ)
    os.environ.update(_notebook_env())
    try:
        return (yield)
    finally:
        os.environ.clear()
        os.environ.update(saved)


def pytest_unconfigure(config):
    for path in _cache:
        shutil.rmtree(path, ignore_errors=True)
