"""ConfigError and the one-line words of every config problem: a pydantic error, an unknown key
with the closest allowed one, a type annotation and its constraints in words."""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Iterable
from typing import Annotated, Any, Literal

from pydantic import BaseModel

INT32 = 2**31  # integers that end up as int32 values on the device stay below this


class ConfigError(ValueError):
    """A config that cannot be used; the message names the key and what is allowed."""


def closest(name: str, allowed: Iterable[str]) -> str | None:
    """The allowed name closest to `name`, ignoring case (nntype0 -> NNType0); None: none close."""
    by_case = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(str(name).lower(), list(by_case), n=1)
    return by_case[close[0]] if close else None


# ----------------------------------------------------------------------------- messages


def clip(text: str, most: int = 80) -> str:
    """`text` cut to `most` characters (with an ellipsis): a long --set is not echoed whole."""
    return text if len(text) <= most else text[: most - 3] + "..."


def show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def yaml_type(value: Any) -> str:
    if value is None:
        return "null"
    for tp, word in ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string")):
        if isinstance(value, tp):
            return word
    if isinstance(value, (list, tuple)):
        return "list"
    return "mapping" if isinstance(value, dict) else type(value).__name__


def unknown(key: str, allowed: Iterable[str], what: str = "key") -> ConfigError:
    allowed = list(allowed)
    parent, _, leaf = key.rpartition(".")
    close = closest(leaf, allowed)
    hint = f" Did you mean '{close}'?" if close else ""
    where = f" in '{clip(parent)}'" if parent else ""
    return ConfigError(
        f"unknown {what} '{clip(key)}'.{hint} Allowed{where}: {', '.join(allowed) or '(none)'}"
    )


def _number(x: Any) -> str:
    return "2^31" if x == INT32 else f"{x}"


_WORDS = {
    bool: ("true or false", "booleans"),
    int: ("an integer", "integers"),
    float: ("a number", "numbers"),
    str: ("a string", "strings"),
}


def describe(tp: Any, metadata: Iterable[Any] = (), plural: bool = False) -> str:
    """Human words for a type annotation and its constraints: "an integer >= 4"."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Annotated:  # constraints given as Field(...) hold theirs in .metadata
        extra = [x for m in tp.__metadata__ for x in getattr(m, "metadata", [m])]
        return describe(args[0], (*extra, *metadata), plural)
    if origin in (typing.Union, types.UnionType):
        words = [describe(a, metadata, plural) for a in args if a is not type(None)]
        return " or ".join((["null"] if type(None) in args else []) + words)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            text = f"a list of {describe(args[0], plural=True)}"
        elif len(set(args)) == 1:
            text = f"a list of {len(args)} {describe(args[0], plural=True)}"
        else:
            text = "a list [" + ", ".join(describe(a) for a in args) + "]"
    elif origin is dict or tp is dict:
        text = "a mapping"
    else:
        text = _WORDS.get(tp, (getattr(tp, "__name__", str(tp)),) * 2)[plural]
    bound = {
        k: getattr(m, k)
        for m in metadata
        for k in ("ge", "gt", "le", "lt", "multiple_of", "min_length")
        if getattr(m, k, None) is not None
    }
    if bound.get("min_length"):
        text = text.replace("a ", "a non-empty ", 1)
    if "multiple_of" in bound:
        m = bound["multiple_of"]
        text = f"multiples of {m}" if plural else f"a multiple of {m}"
    if "ge" in bound and "le" in bound:
        return f"{text} in [{_number(bound['ge'])}, {_number(bound['le'])}]"
    ops = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}
    limits = [f"{ops[k]} {_number(v)}" for k, v in bound.items() if k in ops]
    return " ".join([text, " and ".join(limits)]) if limits else text


def _field(cls: Any, name: str) -> tuple[Any, list[Any]] | None:
    """(annotation, constraints) of field `name` of a model or dataclass; None: no such field."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        info = cls.model_fields.get(name)
        return None if info is None else (info.annotation, info.metadata)
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls, include_extras=True)
        return (hints[name], []) if name in hints else None
    return None


def _fields(cls: Any) -> list[str]:
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return list(cls.model_fields)
    return [f.name for f in dataclasses.fields(cls)]


_CONSTRAINTS = {
    "greater_than",
    "greater_than_equal",
    "less_than",
    "less_than_equal",
    "multiple_of",
    "too_short",
    "string_too_short",
}


def _record(tp: Any) -> bool:
    """A model or dataclass: a record whose fields the key walks into."""
    return dataclasses.is_dataclass(tp) or (isinstance(tp, type) and issubclass(tp, BaseModel))


def message_of(error: dict, root: Any, data: Any, prefix: str = "") -> str:
    """One line for a pydantic error; `prefix` replaces the first part of its key."""
    loc = [str(p) for p in error["loc"]]
    cls, value, leaf, depth = root, data, None, 0
    while depth < len(loc) and leaf is None:  # walk down the records to the field that failed
        found = _field(cls, loc[depth])
        if found is None:
            break
        value = value.get(loc[depth]) if isinstance(value, dict) else None
        depth += 1
        if _record(found[0]):
            cls = found[0]
        else:
            leaf = found
    parts = loc[:depth]
    if prefix:
        parts = [prefix, *parts[1:]]
    key, kind = ".".join(parts), error["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        what = "option" if prefix.startswith("algorithms.") else "key"
        return str(unknown(".".join([*parts, *loc[depth:]]), _fields(cls), what))
    if kind == "value_error":
        message = str(error["ctx"]["error"])
        if leaf is None:  # a record's own check (__post_init__): it names the field first
            field = next((f for f in _fields(cls) if message.startswith(f"{f} ")), None)
            return f"{key}.{message}" if field else f"{key}: {message}"
        if message.startswith("must"):
            return f"{key} {message}, got {show(value)}"
        return f"{key}: {message}"
    if leaf is None:
        return (
            f"{key}: expected a mapping of keys to values, got {show(value)} ({yaml_type(value)})"
        )
    expected = describe(*leaf)
    if kind == "finite_number":
        return f"{key} must be {expected.replace('number', 'finite number')}, got {show(value)}"
    if kind in _CONSTRAINTS:
        return f"{key} must be {expected}, got {show(value)}"
    return f"{key}: expected {expected}, got {show(value)} ({yaml_type(value)})"
