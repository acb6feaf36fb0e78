"""The top-level API (evoloco/__init__.py, evoloco/api.py): a cheap import, the names it gives,
make_evaluator against plain MuJoCo in C (tests.reference, written without evoloco), and the
loop of docs/api.md run as written."""

import importlib
import importlib.metadata
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import evoloco
from evoloco import config as config_mod
from evoloco import creature, genome, rollout
from tests.reference import c_distances

REPO = Path(__file__).resolve().parent.parent
N, STEPS = 8, 40
SMALL = [
    f"evolution.population={N}",
    f"evolution.steps={STEPS}",
    "study.architectures=[NNType3]",
    "physics.impl=c",
]


def test_import_evoloco_loads_neither_jax_nor_mujoco():
    code = (
        "import sys, evoloco; "
        "print(evoloco.__version__, 'jax' in sys.modules, 'mujoco' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.split()
    assert out == [importlib.metadata.version("evoloco"), "False", "False"]


def test_top_level_names_are_their_modules_own():
    for name in evoloco.__all__[1:]:
        module = importlib.import_module(f"evoloco.{evoloco._LAZY[name]}")
        assert getattr(evoloco, name) is getattr(module, name), name
        assert name in dir(evoloco)
    assert evoloco.load_config is config_mod.load_config
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        evoloco.nope  # noqa: B018
    from evoloco import rollout as submodule  # a submodule still imports past __getattr__

    assert submodule is rollout


def test_every_module_is_in_the_reference():
    """docs/build_api.py documents every module under evoloco/ (pkgutil), new ones included."""
    sys.path.insert(0, str(REPO / "docs"))
    try:
        build_api = importlib.import_module("build_api")
    finally:
        sys.path.remove(str(REPO / "docs"))
    files = {
        ".".join(("evoloco", *p.relative_to(REPO / "evoloco").with_suffix("").parts))
        for p in (REPO / "evoloco").rglob("*.py")
    }
    files = {f.removesuffix(".__init__") for f in files}
    assert set(build_api.package_modules("evoloco")) == files


@pytest.fixture(scope="module")
def config():
    return evoloco.load_config("quick", SMALL)


@pytest.fixture(scope="module")
def population():
    return genome.init_population(jax.random.key(11), N)


@pytest.fixture(scope="module")
def evaluated(config, population):
    objectives, failed = jax.jit(evoloco.make_evaluator(config))(population)
    return np.asarray(objectives), np.asarray(failed)


def test_the_evaluator_is_plain_mujoco(config, population, evaluated):
    """f1 of the C reference (its controller in float64: close, not equal), f2 the switches on."""
    objectives, failed = evaluated
    assert objectives.shape == (N, 2) and objectives.dtype == np.float32 and failed.shape == (N,)
    spec = config.creature
    reference = c_distances(creature.build_model(spec), population, 3, STEPS, spec.substeps)
    np.testing.assert_allclose(-objectives[:, 0], reference, atol=2e-3)
    assert np.abs(-objectives[:, 0] - reference).max() < 0.1 * reference.max()
    np.testing.assert_array_equal(objectives[:, 1], np.asarray(population.rho).sum(-1))
    assert not failed.any()


def test_several_evaluations_of_position_free_physics_agree(population, evaluated):
    """evolution.evaluations=2, mean: C physics does not depend on the batch position, so each
    genome's two f1 are equal, and so is their mean."""
    twice = evoloco.load_config("quick", [*SMALL, "evolution.evaluations=2"])
    objectives, failed = jax.jit(evoloco.make_evaluator(twice))(population)
    np.testing.assert_array_equal(np.asarray(objectives), evaluated[0])
    np.testing.assert_array_equal(np.asarray(failed), evaluated[1])


def test_evaluator_errors_are_one_line(config, population):
    several = evoloco.load_config("quick")
    with pytest.raises(ValueError, match=r"names 2 architectures \(NNType0, NNType3\): choose one"):
        evoloco.make_evaluator(several)
    with pytest.raises(ValueError, match="unknown architecture 'NNType9'"):
        evoloco.make_evaluator(config, "NNType9")
    with pytest.raises(ValueError, match="unknown architecture code 7"):
        evoloco.make_evaluator(config, 7)
    evaluate = evoloco.make_evaluator(config, 3)
    with pytest.raises(ValueError, match=f"evolution.population = {N} genomes, not 5"):
        evaluate(jax.tree.map(lambda x: x[:5], population))


def _docs_loop() -> str:
    text = (REPO / "docs" / "api.md").read_text()
    section = text.split("## An evolution loop in ten lines", 1)[1]
    (code,) = re.findall(r"^```python\n(.*?)^```", section.split("\n## ", 1)[0], re.S | re.M)
    return code


@pytest.mark.slow  # ten generations of SPANN
def test_the_docs_loop_runs_as_written_and_evolves(capsys):
    code = _docs_loop()
    assert len([line for line in code.splitlines() if line.strip()]) <= 13  # ten, with imports
    space = {"__name__": "docs_api"}
    exec(compile(code, "docs/api.md", "exec"), space)
    lines = [line.split() for line in capsys.readouterr().out.splitlines()]
    assert [int(g) for g, _, _ in lines] == list(range(10))
    best = [float(f1) for _, f1, _ in lines]
    assert all(math.isfinite(b) and b > 0 for b in best)
    assert best == sorted(best)  # SPANN keeps its non-dominated set: the best f1 never drops
    assert all(1 <= int(front) <= 16 for _, _, front in lines)  # f2 takes 16 values, 0..15
    # the best genome as evolution scored it, replayed in plain MuJoCo (C, float64 controller)
    state, spec = space["state"], space["config"].creature
    k = int(np.argmin(np.asarray(state.objectives[:, 0])))
    one = jax.tree.map(lambda x: x[k : k + 1], state.population)
    replayed = c_distances(creature.build_model(spec), one, 3, 100, spec.substeps)[0]
    assert abs(replayed - best[-1]) < 0.1 * best[-1], (replayed, best[-1])
    assert best[-1] == pytest.approx(float(-state.objectives[k, 0]))


def _build_api(out: Path, *package: str, path: Path = REPO) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(path), "JAX_PLATFORMS": "cpu"}
    return subprocess.run(
        [sys.executable, str(REPO / "docs" / "build_api.py"), str(out), *package],
        capture_output=True, text=True, timeout=600, env=env, cwd=path,
    )  # fmt: skip


@pytest.mark.slow  # pdoc imports every module
def test_the_api_reference_builds_from_the_docstrings():
    """pdoc writes docs/api/ (git-ignored; docs/api.md links it) without a problem."""
    out = REPO / "docs" / "api"
    proc = _build_api(out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    page = (out / "evoloco" / "api.html").read_text()
    assert "make_evaluator" in page and "jittable" in page  # its docstring, rendered
    assert (out / "index.html").is_file() and (out / "evoloco" / "physics" / "base.html").is_file()


def test_the_reference_build_fails_on_a_broken_docstring(tmp_path):
    package = tmp_path / "brokenpkg"
    package.mkdir()
    (package / "__init__.py").write_text('"""A package."""\n')
    (package / "mod.py").write_text(
        '"""A module."""\n\n\n'
        "def f(x: int, y: int) -> int:\n"
        '    """Add.\n\n    Args:\n      x: one.\n      z: no such parameter.\n    """\n'
        "    return x + y\n\n\n"
        'def g(x: "Nowhere") -> None:\n    """An annotation that names nothing."""\n'
    )
    proc = _build_api(tmp_path / "out", "brokenpkg", path=tmp_path)
    assert proc.returncode == 1
    lines = proc.stderr.splitlines()
    assert "build_api: brokenpkg.mod.f: Args names 'z', which is no parameter" in lines, lines
    assert any("Error parsing type annotation Nowhere for brokenpkg.mod.g" in ln for ln in lines)
