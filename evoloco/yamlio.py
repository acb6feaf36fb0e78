"""YAML as evoloco reads and writes its configs: PyYAML's safe loader with YAML 1.2 numbers and
bounds, so that a file is read as the user meant it and a hostile one is refused at once.

- Numbers are YAML 1.2's: 2e-4 is a float (YAML 1.1 wants a dot), 017 the integer 17 (YAML 1.1:
  octal 15), 0o17 octal, 0x1F hex, 1:30 a string (YAML 1.1: sexagesimal 90). `Dumper` quotes a
  string that `Loader` would read as a number, so values round-trip.
- Refused (`Refused`, a yaml.YAMLError with the line and column): nesting deeper than MAX_DEPTH,
  more than MAX_NODES values with every alias expanded (an alias bomb: measured on the composed
  graph, each shared node once, so in time linear in the text), an alias inside the value it
  names, a key that is a list or mapping, a mapping with the same key twice, an integer too long
  for Python to read. evoloco.config reads at most MAX_FILE_BYTES of a file.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

MAX_FILE_BYTES = 2**20  # a config file larger than 1 MiB is refused (it is a few KB)
MAX_NODES = 100_000  # values in one YAML document, every alias expanded (an alias bomb is refused)
MAX_DEPTH = 32  # nesting of YAML collections, aliases expanded (a config nests 3 or 4 deep)
INT_TAG = "tag:yaml.org,2002:int"


class Refused(yaml.constructor.ConstructorError):
    """YAML that is well formed but refused: past a bound, or a key that is not a plain value."""


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _too_big(problem: str, mark: Any) -> yaml.YAMLError:
    return Refused(None, None, problem, mark)


class Loader(yaml.SafeLoader):
    """yaml.SafeLoader with YAML 1.2 integers (017 is 17, not YAML 1.1's octal 15; 1:30 is a
    string, not 90), that refuses a mapping with the same key twice, a key that is not a plain
    value (`? [a, b]`), nesting deeper than MAX_DEPTH and more than MAX_NODES values (aliases
    expanded), before anything is built."""

    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise _too_big(f"nested deeper than {MAX_DEPTH} levels", mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self) -> Any:
        node = super().compose_document()
        _check_expanded(node)
        return node

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen = set()
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                kind = "list" if isinstance(key_node, yaml.SequenceNode) else "mapping"
                raise _too_big(f"a key must be a plain name, not a {kind}", key_node.start_mark)
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {_short(key)}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        """YAML 1.2 core integers: decimal (leading zeros allowed, _ between digits), 0o, 0x."""
        text = self.construct_scalar(node).replace("_", "")
        sign, digits = (-1, text[1:]) if text[:1] == "-" else (1, text.lstrip("+"))
        base = {"0o": 8, "0x": 16}.get(digits[:2].lower(), 10)
        try:
            return sign * int(digits[2:] if base != 10 else digits, base)
        except ValueError:  # Python's bound on the digits of an integer read from text
            raise _too_big(f"an integer of {len(digits)} digits", node.start_mark) from None


def _check_expanded(root: Any) -> None:
    """Refuse a document whose values, every alias expanded, number more than MAX_NODES or nest
    deeper than MAX_DEPTH, or that holds itself (a recursive alias); shared nodes are measured
    once, so the check takes time in the size of the text."""
    measured: dict[int, tuple[int, int]] = {}  # id(node) -> (values, depth) expanded
    open_: set[int] = set()

    def measure(node: Any, depth: int) -> tuple[int, int]:
        key = id(node)
        if key in open_:
            raise _too_big("an alias refers to the value that holds it", node.start_mark)
        if key not in measured:
            if depth > MAX_DEPTH:
                raise _too_big(
                    f"nested deeper than {MAX_DEPTH} levels (aliases expanded)", node.start_mark
                )
            open_.add(key)
            children = (
                node.value
                if isinstance(node, yaml.SequenceNode)
                else (
                    [n for pair in node.value for n in pair]
                    if isinstance(node, yaml.MappingNode)
                    else []
                )
            )
            size, height = 1, 1
            for child in children:
                n, h = measure(child, depth + 1)
                size, height = size + n, max(height, h + 1)
                if size > MAX_NODES:
                    raise _too_big(
                        f"more than {MAX_NODES} values with its aliases expanded (an alias bomb?)",
                        node.start_mark,
                    )
            open_.discard(key)
            measured[key] = (size, height)
        size, height = measured[key]
        if depth + height - 1 > MAX_DEPTH:
            raise _too_big(
                f"nested deeper than {MAX_DEPTH} levels (aliases expanded)", node.start_mark
            )
        return size, height

    if root is not None:
        measure(root, 1)


# YAML 1.2 floats: PyYAML (YAML 1.1) wants a dot in a float, so that 2e-4 would be a string.
# The loader reads them as numbers and the dumper quotes a string that looks like one.
FLOAT_1_2 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
INT_1_2 = re.compile(r"^(?:[-+]?[0-9](?:_?[0-9])*|0o[0-7]+|0x[0-9a-fA-F]+)$")
Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != INT_TAG]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
Loader.add_implicit_resolver(INT_TAG, INT_1_2, list("-+0123456789"))
Loader.add_implicit_resolver("tag:yaml.org,2002:float", FLOAT_1_2, list("-+0123456789."))
Loader.add_constructor(INT_TAG, Loader.construct_yaml_int)


class Dumper(yaml.SafeDumper):
    """yaml.SafeDumper that quotes what Loader would read as a float or an integer."""


Dumper.add_implicit_resolver("tag:yaml.org,2002:float", FLOAT_1_2, list("-+0123456789."))
Dumper.add_implicit_resolver(INT_TAG, INT_1_2, list("-+0123456789"))


def load(text: str) -> Any:
    return yaml.load(text, Loader=Loader)  # a SafeLoader subclass
