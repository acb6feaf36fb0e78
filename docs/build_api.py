"""Build the API reference from the docstrings with pdoc, into docs/api/ (git-ignored), and fail
on what would make it wrong.

    python docs/build_api.py [OUT_DIR]       # then open OUT_DIR/index.html (default docs/api)

Exit 1, with one line each, for: a module pdoc cannot import, a warning of pdoc's (an annotation
it cannot resolve, a docstring it cannot read), and a Google-style `Args:` entry that names no
parameter of its function. Two limitations of pdoc's own are let through, each checked to be
one: the generated __init__ of a NamedTuple in a module with `from __future__ import annotations`
(pdoc resolves its annotations outside the module), and annotations written under
`if TYPE_CHECKING:` that pdoc cannot run.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import re
import sys
import warnings
from pathlib import Path

import pdoc
import pdoc.doc
import pdoc.extract
import pdoc.render

REPO = Path(__file__).resolve().parent.parent
NAMEDTUPLE_INIT = re.compile(
    r"Error parsing type annotation .* for (?P<owner>[\w.]+)\.__init__\. Import of \w+ failed"
)
TYPE_CHECKING_ONLY = re.compile(
    r"(Failed to run TYPE_CHECKING code while parsing .* type annotation for (?P<a>[\w.]+):"
    r"|Error parsing type annotation .* for (?P<b>[\w.]+)\. Import of \w+ failed)"
)
ARGS = re.compile(r"^(\s*)Args:\s*$")
ENTRY = re.compile(r"^(?P<name>\*{0,2}\w+)(\s*\([^)]*\))?:")


def _object(fullname: str) -> object:
    """The object a dotted evoloco name stands for."""
    parts = fullname.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            obj = getattr(obj, part)
        return obj
    raise LookupError(fullname)


def _is_namedtuple(obj: object) -> bool:
    return isinstance(obj, type) and issubclass(obj, tuple) and hasattr(obj, "_fields")


def _uses_type_checking(fullname: str) -> bool:
    """Whether the module of `fullname` imports names for annotations under TYPE_CHECKING."""
    module = inspect.getmodule(_object(fullname))
    return module is not None and "if TYPE_CHECKING:" in inspect.getsource(module)


def pdoc_limitation(message: str) -> bool:
    """A warning that is pdoc's own limitation (see the module docstring), not the code's."""
    found = NAMEDTUPLE_INIT.search(message)
    if found and _is_namedtuple(_object(found["owner"])):
        return True
    found = TYPE_CHECKING_ONLY.search(message)
    return bool(found) and _uses_type_checking(found["a"] or found["b"])


def documented_args(docstring: str) -> list[str]:
    """The parameter names the Google-style `Args:` sections of a docstring list (an entry is a
    line `name: ...` or `name (type): ...` at the section's first indentation)."""
    names, indent, inside = [], None, False
    for line in docstring.splitlines():
        if ARGS.match(line):
            inside, indent = True, None
            continue
        if not inside or not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        indent = depth if indent is None else indent
        if depth < indent:  # the next section
            inside = False
        elif depth == indent:
            entry = ENTRY.match(line.strip())
            if entry:
                names.append(entry["name"].lstrip("*"))
    return names


def _functions(module: pdoc.doc.Module):
    """Every function and method pdoc documents in `module`."""
    todo = list(module.members.values())
    while todo:
        member = todo.pop()
        if isinstance(member, pdoc.doc.Function):
            yield member
        elif isinstance(member, pdoc.doc.Class) and member.modulename == module.modulename:
            todo.extend(member.own_members)


def stale_args(module: pdoc.doc.Module) -> list[str]:
    """'NAME: Args names X, which is no parameter' for each such entry in `module`."""
    found = []
    for function in _functions(module):
        if function.modulename != module.modulename:
            continue
        try:
            parameters = set(inspect.signature(function.obj).parameters)
        except (TypeError, ValueError):
            continue
        for name in documented_args(inspect.getdoc(function.obj) or ""):
            if name not in parameters:
                found.append(f"{function.fullname}: Args names {name!r}, which is no parameter")
    return found


def package_modules(package: str) -> list[str]:
    """`package` and every module under it (evoloco's __all__ names its top-level functions, not
    its submodules, so pdoc is given each one)."""
    root = importlib.import_module(package)
    found = pkgutil.walk_packages(root.__path__, prefix=f"{package}.")
    return [package, *sorted(m.name for m in found)]


def pdoc_specs(names: list[str]) -> list[str]:
    """The fewest of `names`, in order, whose pdoc expansion (a package without __all__ brings its
    submodules) covers them all: pdoc warns of a module given twice."""
    specs, covered = [], set()
    for name in names:
        if name not in covered:
            specs.append(name)
            covered.update(pdoc.extract.walk_specs([name]))
    return specs


def build(out: Path, package: str = "evoloco") -> list[str]:
    """Write the reference of `package` into `out` (index.html, one page per module); the
    problems found (none: [])."""
    problems: list[str] = []
    pdoc.render.configure(docformat="google", footer_text=package)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names = package_modules(package)
        pdoc.pdoc(*pdoc_specs(names), output_directory=out)
        modules = [pdoc.doc.Module.from_name(name) for name in names]
    for warning in caught:
        message = str(warning.message)
        if warning.filename.startswith(os.path.dirname(pdoc.__file__)):
            if not pdoc_limitation(message):
                problems.append(f"pdoc: {message.splitlines()[0]}")
    for module in modules:
        problems.extend(stale_args(module))
    return problems


def main(argv: list[str]) -> int:
    """`python docs/build_api.py [OUT_DIR [PACKAGE]]`: 0 built, 1 problems (one line each)."""
    os.environ["MUJOCO_GL"] = "disable"  # before MuJoCo loads, as the evoloco command does
    out = Path(argv[1]) if len(argv) > 1 else REPO / "docs" / "api"
    problems = build(out, *argv[2:3])
    for line in problems:
        print(f"build_api: {line}", file=sys.stderr)
    if not problems:
        print(f"build_api: {out / 'index.html'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
