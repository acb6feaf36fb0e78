"""The physics backends are one concept: every impl name is a backend, and no module outside
evoloco/physics/, the benchmarks included, compares an impl name or looks a backend up by one
(it asks the Engine that physics.prepare made)."""

import ast
from pathlib import Path

import mujoco
import pytest

import evoloco
from evoloco import creature, physics
from evoloco.physics import mujoco_c

PACKAGE = Path(evoloco.__file__).parent
BENCHMARKS = PACKAGE.parent / "benchmarks"
IMPL_NAMES = {*physics.BACKENDS, physics.AUTO}
# what looks a backend up by name, or resolves "auto": physics' own business
LOOKUPS = {"backend", "resolve", "resolve_impl", "BACKENDS"}  # physics.NAME, or imported
UNIQUE = {"resolve_impl"}  # anywhere (render.py has its own BACKENDS: of OpenGL)


def _literals(node: ast.AST) -> set[str]:
    """The string constants of a node, and of a tuple, list or set of them."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(set(), *(_literals(e) for e in node.elts))
    return set()


def impl_comparisons(source: str) -> list[tuple[int, str]]:
    """(line, what) for each comparison or `in` test against an impl name, dict key that is one,
    use of MJX's `Impl` enum, and lookup of a backend by name (LOOKUPS) in `source`."""
    found, tree = [], ast.parse(source)
    imported = {
        a.asname or a.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evoloco.physics")
        for a in node.names
        if a.name in LOOKUPS
    }
    for node in ast.walk(tree):
        names = set()
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                names |= _literals(side)
        elif isinstance(node, ast.Dict):
            for key in node.keys:
                names |= _literals(key) if key is not None else set()
        elif isinstance(node, ast.Attribute) and node.attr == "Impl":
            names.add("Impl")
        elif isinstance(node, ast.Attribute) and node.attr in LOOKUPS:
            on_physics = isinstance(node.value, ast.Name) and node.value.id == "physics"
            names |= {node.attr} if on_physics or node.attr in UNIQUE else set()
        elif isinstance(node, ast.Name):
            names |= {node.id} & (UNIQUE | imported)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evoloco.physics"):
            names |= {a.name for a in node.names} & LOOKUPS
        found += [(node.lineno, name) for name in sorted(names & (IMPL_NAMES | {"Impl", *LOOKUPS}))]
    return sorted(found)


def test_the_checker_sees_an_impl_comparison_and_a_lookup():
    source = (
        'if spec.impl == "warp":\n    pass\n'
        'calls = impl in ("c", "x")\n'
        'LIBS = {"jax": 1}\n'
        "if d.impl == mjx.Impl.WARP:\n    pass\n"
        'ok = name == "spann" and "auto-save" in text\n'
        "where = path.resolve() / engine.backend.name\n"
        "b = physics.backend(name)\n"
        "b = physics.BACKENDS[name]\n"
        "from evoloco.physics import resolve\n"
        "impl = resolve(x)\n"
        "options = {'impl': args.impl, 'steps': 3}\n"
    )
    assert impl_comparisons(source) == [
        (1, "warp"), (3, "c"), (4, "jax"), (5, "Impl"), (9, "backend"), (10, "BACKENDS"),
        (11, "resolve"), (12, "resolve"),
    ]  # fmt: skip


def test_no_module_outside_the_physics_compares_an_impl_name_or_looks_a_backend_up():
    found = {}
    sources = [*PACKAGE.rglob("*.py"), *BENCHMARKS.glob("*.py")]
    assert len(sources) > 40 and BENCHMARKS / "throughput.py" in sources
    for path in sorted(sources):
        if (PACKAGE / "physics") in path.parents:
            continue
        hits = impl_comparisons(path.read_text())
        if hits:
            found[str(path.relative_to(PACKAGE.parent))] = hits
    assert found == {}, (
        "impl names compared, or backends looked up by name, outside evoloco/physics/ "
        f"(file: [(line, name)]): {found}"
    )


def test_every_impl_is_a_backend():
    assert set(physics.IMPLS) == IMPL_NAMES and physics.Settings().impl == physics.AUTO
    for name, backend in physics.BACKENDS.items():
        assert backend.name == name
        assert backend.home_axis in (None, 0)
        assert "mujoco" in backend.libraries
    # the C backend flags MuJoCo's bad-state warnings, the ones its host side reads
    c_flags = {int(mujoco.mjtWarning.__members__[f]) for f in physics.BACKENDS["c"].failure_flags}
    assert c_flags == set(mujoco_c.BAD)


def test_auto_is_resolved_by_prepare_and_an_unknown_impl_refused():
    with pytest.raises(ValueError, match="impl must be one of"):
        physics.Settings(impl="cuda")
    engine = physics.prepare(creature.QuadrupedSpec(), physics.Settings())
    assert engine.impl == physics.resolve("auto") and engine.impl in physics.BACKENDS
