"""The package's import graph, read from the source (ast): no cycle among evoloco modules, and no
import of an evoloco module inside a function (which would hide a cycle)."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import evoloco

PACKAGE = Path(evoloco.__file__).parent


def _modules() -> dict[str, ast.Module]:
    """The package's modules by name; a subpackage (evoloco/physics/) is one node, its files'
    statements together."""
    files = {p.stem: [p] for p in sorted(PACKAGE.glob("*.py")) if p.stem != "__init__"}
    for sub in sorted(PACKAGE.iterdir()):
        if (sub / "__init__.py").is_file():
            files[sub.name] = sorted(sub.glob("*.py"))
    return {
        name: ast.Module(
            body=[n for p in paths for n in ast.parse(p.read_text(), filename=str(p)).body],
            type_ignores=[],
        )
        for name, paths in files.items()
    }


def _evoloco_names(node: ast.AST, known: set[str]) -> set[str]:
    """The evoloco modules an Import / ImportFrom node brings in."""
    if isinstance(node, ast.Import):
        parts = [a.name.split(".") for a in node.names]
        return {p[1] for p in parts if p[0] == "evoloco" and len(p) > 1}
    if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
        parts = node.module.split(".")
        if parts[0] != "evoloco":
            return set()
        if len(parts) > 1:
            return {parts[1]}
        return {a.name for a in node.names if a.name in known}
    return set()


def _imports(tree: ast.Module, known: set[str]) -> tuple[set[str], list[tuple[int, str]]]:
    """(modules imported at module level, [(line, module)] imported inside a function)."""
    top, inner = set(), []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            names = _evoloco_names(child, known)
            if names:
                if in_function:
                    inner.extend((child.lineno, n) for n in sorted(names))
                else:
                    top.update(names)
            is_function = isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            visit(child, in_function or is_function)

    visit(tree, False)
    return top, inner


def _graph() -> tuple[dict[str, set[str]], dict[str, list[tuple[int, str]]]]:
    modules = _modules()
    known = set(modules)
    graph, inner = {}, {}
    for name, tree in modules.items():
        top, hidden = _imports(tree, known)
        # a subpackage's files import each other: no edge
        graph[name], inner[name] = top - {name}, [(n, m) for n, m in hidden if m != name]
    return graph, inner


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle found by a depth-first search (each reported once from its first node)."""
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                found.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for start in sorted(graph):
        if start not in state:
            visit(start, [start])
    return found


def test_the_checker_sees_cycles_and_inner_imports():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    tree = ast.parse(
        "import os\nfrom evoloco import rollout, stats\nimport evoloco.pareto as p\n"
        "def f():\n    from evoloco.genome import Genome\n    import numpy\n"
    )
    top, inner = _imports(tree, {"rollout", "stats", "pareto", "genome"})
    assert top == {"rollout", "stats", "pareto"} and inner == [(5, "genome")]


ENTRY = "cli"  # the entry point: it imports the commands (and JAX) once the command line parsed


def test_no_import_cycle_among_evoloco_modules():
    graph, inner = _graph()
    assert "runner" in graph and "rundir" in graph["runner"]
    assert "physics" in graph["rollout"] and "physics" in graph["config_schema"]  # its Settings
    assert "mujoco_c" not in graph  # the C half lives in physics/ (one node)
    with_inner = {m: graph[m] | {n for _, n in inner[m]} for m in graph}
    assert _cycles(with_inner) == []


def test_no_evoloco_import_inside_a_function():
    graph, inner = _graph()
    hidden = {m: lines for m, lines in inner.items() if lines and m != ENTRY}
    assert hidden == {}, f"imports of evoloco modules inside functions: {hidden}"
    # the entry point's deferred import cannot close a cycle: no module imports the entry point
    assert [n for _, n in inner[ENTRY]] == ["commands"]
    assert not [m for m in graph if ENTRY in graph[m] | {n for _, n in inner[m]}]


def test_run_directory_readers_do_not_import_the_runner():
    graph, _ = _graph()
    for reader in ("report", "render", "rundir"):
        assert not {"runner", "cli", "commands"} & graph[reader], reader


def _import_without_warp(verbose: str) -> subprocess.CompletedProcess:
    code = (
        "import sys; sys.modules['warp'] = None; from evoloco import rollout, study, runner; "
        "from evoloco.physics import mjx_jax; mjx_jax.mjx()"  # mujoco.mjx, imported on first use
    )
    env = dict(os.environ, EVOLOCO_VERBOSE=verbose, JAX_PLATFORMS="cpu")
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )


def test_an_absent_optional_warp_says_nothing_unless_asked():
    quiet, verbose = _import_without_warp("0"), _import_without_warp("1")
    assert quiet.returncode == 0 and verbose.returncode == 0, quiet.stderr + verbose.stderr
    assert quiet.stdout == ""
    assert "Failed to import warp" in verbose.stdout  # mujoco.mjx's own message, when asked for


@pytest.mark.parametrize("argv", [["--help"], ["evolve", "--help"], ["evolve", "--no-such-flag"]])
def test_help_and_usage_errors_answer_before_jax_loads(argv):
    code = (
        "import sys\nfrom evoloco import cli\ntry:\n    cli.main(sys.argv[1:])\n"
        "except SystemExit as done:\n    print('exit', done.code, 'jax' in sys.modules)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.stdout.splitlines()[-1] == f"exit {2 if 'no-such' in argv[-1] else 0} False"
