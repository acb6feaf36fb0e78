"""Compiling the programs a run uses, ahead of time, at once and in sight: one progress line per
program (what it is, its shapes), then how long it took and whether JAX's persistent compile cache
gave it (the CLI keeps that cache in ~/.cache/evoloco/jax, see evoloco.cli) or keeps it for next
time.

On the CPU, XLA's backend optimisation level (LLVM's) is lowered (benchmarks/NOTES.md, "Compile
time"): with MJX physics, a program that simulates many creature-steps in a run (generation 0, the
chunks of generations) compiles at level 1, about a third faster than the default and its code as
fast; one that simulates few (BRIEF_WORK or fewer: the report's replay, a short study) at level 0,
3-4x faster, its code 2x slower. With the physics on the host (impl "c", the CPU's default, and
"rollout") every program compiles at level 0: what XLA compiles (controllers, algorithms) is a
small share of the work. The level changes rounding, so results are bit for bit those of the
same level only; an XLA_FLAGS that sets --xla_backend_optimization_level wins.
"""

from __future__ import annotations

import concurrent.futures
import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax

from evoloco import physics
from evoloco.rundir import log

CACHE_HIT = "/jax/compilation_cache/cache_hits"
CACHE_MISS = "/jax/compilation_cache/cache_misses"
LEVEL = "xla_backend_optimization_level"
LONG_LEVEL = 1  # about 35% less compile than the default, code as fast (CPU, 2 cores)
BRIEF_LEVEL = 0  # compile 3-4x faster than the default, code 2x slower
# At ~1,500 creature-steps/s (2 cores), level 0 saves ~15 s of compile and costs ~15 s of
# simulation at 20,000 creature-steps.
BRIEF_WORK = 20_000
HOST_NOTE = ", not cached: it calls C MuJoCo on the host (JAX caches no such program)"


def cpu_options(creature_steps: int, engine: physics.Engine) -> dict[str, Any] | None:
    """Compile options for a program that will simulate `creature_steps` (creatures x control
    steps, over all its calls in this run) with `engine`: XLA's optimisation level on the CPU,
    BRIEF_LEVEL up to BRIEF_WORK or where the physics runs on the host (impl "c": XLA compiles
    only the controllers and the algorithms), else LONG_LEVEL; None on other backends or where
    XLA_FLAGS sets the level."""
    if jax.default_backend() != "cpu" or LEVEL in os.environ.get("XLA_FLAGS", ""):
        return None
    brief = engine.backend.calls_host or creature_steps <= BRIEF_WORK
    return {LEVEL: BRIEF_LEVEL if brief else LONG_LEVEL}


class Program(NamedTuple):
    """A program to compile: its name and shapes (for the progress lines), how to lower it, its
    compile options (`cpu_options`), and whether it calls back into Python (the physics of impl
    "c"), which JAX's persistent cache never keeps."""

    name: str
    shapes: str
    lower: Callable[[], jax.stages.Lowered]
    options: dict[str, Any] | None = None
    calls_host: bool = False


def compile_programs(programs: Sequence[Program]) -> dict[str, jax.stages.Compiled]:
    """{name: compiled} of `programs`: each lowered in turn (tracing holds Python's lock), then all
    compiled at once, a thread each (XLA compiles without that lock). A line as each starts
    ("compiling NAME (SHAPES)") and one as each ends: its seconds from lowering to compiled, and
    whether it came from the persistent cache, is kept in it, or is not cached."""
    events: dict[int, list[str]] = {}  # by compiling thread

    def listen(event: str, **_: Any) -> None:
        if event in (CACHE_HIT, CACHE_MISS):
            events.setdefault(threading.get_ident(), []).append(event)

    def build(program: Program, lowered: jax.stages.Lowered, start: float):
        mine = events[threading.get_ident()] = []
        compiled = lowered.compile(program.options)
        refused = program.calls_host and jax.config.jax_compilation_cache_dir  # by the cache
        return compiled, time.perf_counter() - start, HOST_NOTE if refused else cache_note(mine)

    jax.monitoring.register_event_listener(listen)
    try:
        with concurrent.futures.ThreadPoolExecutor(max(1, len(programs))) as pool:
            pending = {}
            for program in programs:
                log(f"compiling {program.name} ({program.shapes})")
                start = time.perf_counter()
                pending[pool.submit(build, program, program.lower(), start)] = program.name
            compiled = {}
            for done in concurrent.futures.as_completed(pending):  # the lines from this thread
                name = pending[done]
                compiled[name], took, note = done.result()
                log(f"compiled {name} in {took:.1f} s{note}")
            return {program.name: compiled[program.name] for program in programs}
    finally:
        jax.monitoring.unregister_event_listener(listen)


def compile_program(*args: Any, **kwargs: Any) -> jax.stages.Compiled:
    """One program's compile_programs: the arguments are Program's."""
    program = Program(*args, **kwargs)
    return compile_programs([program])[program.name]


def cache_note(events: list[str]) -> str:
    """', from the compile cache', ', kept in the compile cache DIR for next time' or '' (not
    cached: no cache, or a compile shorter than JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS).

    `events`: the JAX monitoring events of the compile; JAX records CACHE_MISS as it writes."""
    if CACHE_HIT in events:
        return ", from the compile cache"
    if CACHE_MISS in events:
        return f", kept in the compile cache {jax.config.jax_compilation_cache_dir} for next time"
    return ""
