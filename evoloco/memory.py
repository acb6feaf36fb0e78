"""Will a study fit? XLA's memory analysis of its compiled programs (arguments + outputs +
temporaries, less donated buffers) against the memory the device has free (GPU: memory_stats();
CPU: MemAvailable of /proc/meminfo, capped by the cgroup's memory.max and ulimit -v;
EVOLOCO_MEMORY_LIMIT, bytes, caps both), and the genomes alone before anything compiles."""

from __future__ import annotations

import resource
from pathlib import Path
from typing import Any

import jax

from evoloco import environ
from evoloco.config import Config
from evoloco.genome import NUM_INPUTS, NUM_OUTPUTS


class RunError(RuntimeError):
    """A run that cannot start: the study does not fit in memory, ..."""


def _gib(n: float) -> str:
    """Bytes in words: GiB, MiB, KiB or bytes, whichever shows them best."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size / 4:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"


def _address_space_left() -> int | None:
    """Bytes this process may still map under its address-space limit (ulimit -v, RLIMIT_AS):
    the limit less its size now (VmSize); None without a limit or where it is unknown."""
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as f:
            size = next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmSize:"))
    except (OSError, StopIteration, ValueError):
        return None
    return max(0, soft - size)


def _host_available() -> int | None:
    """MemAvailable, capped by the cgroup v2 limit (containers) and by the address space this
    process may still map (ulimit -v), in bytes; None if unknown."""
    found = []
    left = _address_space_left()
    if left is not None:
        found.append(left)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except OSError:
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = int(Path("/sys/fs/cgroup/memory.current").read_text())
        if limit != "max":
            found.append(int(limit) - used)
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def available_memory(device: Any = None) -> tuple[int | None, str]:
    """(bytes free for a new program on `device` (default the first), where the number comes from).

    GPU/TPU: bytes_limit - bytes_in_use of device.memory_stats(); CPU: host MemAvailable (cgroup
    capped). EVOLOCO_MEMORY_LIMIT (e.g. 8G) caps it.
    """
    device = device or jax.devices()[0]
    free, source = None, ""
    if device.platform == "cpu":
        free, source = _host_available(), "available on the host"
    else:
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            free = int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
            source = f"free on {getattr(device, 'device_kind', device.platform)}"
    limit = environ.environment().EVOLOCO_MEMORY_LIMIT
    if limit is not None:
        if free is None or limit < free:
            free, source = limit, "allowed by EVOLOCO_MEMORY_LIMIT"
    return free, source


def program_bytes(compiled: Any) -> int:
    """Device bytes a compiled program holds while it runs: arguments + outputs + temporaries,
    less the outputs that reuse donated arguments (XLA's memory analysis)."""
    m = compiled.memory_analysis()
    if m is None:
        return 0
    return (
        m.argument_size_in_bytes
        + m.output_size_in_bytes
        + m.temp_size_in_bytes
        - m.alias_size_in_bytes
    )


def genome_bytes(config: Config) -> int:
    """Bytes of every experiment's population and its children as float32 genomes: a floor under
    any program of the study, known before compiling."""
    e, s = config.evolution, config.study
    h = e.num_hidden
    per_genome = 4 * ((1 + NUM_INPUTS + h) * (h + NUM_OUTPUTS) + h + 2)
    return 2 * len(s.algorithms) * len(s.architectures) * len(s.seeds) * e.population * per_genome


THESIS_HIDDEN = 15  # H of the thesis (and the default)


def check_memory(
    compiled: dict[str, Any], config: Config, max_batch: int | None, before: bool = False
) -> None:
    """Refuse (RunError) a study whose largest program needs more memory than is free; with
    before=True (nothing compiled yet), one whose genomes alone (genome_bytes) do not fit."""
    need = {"its genomes": genome_bytes(config)} if before else {}
    need.update({name: program_bytes(c) for name, c in compiled.items()})
    free, source = available_memory()
    if free is None or not need:
        return
    name, most = max(need.items(), key=lambda kv: kv[1])
    if most <= free:
        return
    e, s = config.evolution, config.study
    experiments = len(s.algorithms) * len(s.architectures) * len(s.seeds)
    one = genome_bytes(config) // (2 * experiments * e.population)
    if before and 2 * one > free and e.num_hidden > THESIS_HIDDEN:  # the hidden units, not how many
        raise RunError(
            f"this study needs {_gib(most)} of memory ({name}) but {_gib(free)} is {source}: "
            f"one genome with evolution.num_hidden = {e.num_hidden} hidden units takes "
            f"{_gib(one)}; use fewer hidden units (the thesis uses 15)"
        )
    batch = "all at once" if max_batch is None else f"{max_batch} at once"
    fewer = (
        "simulate fewer creatures in all"
        if before
        else f"simulate fewer creatures at once (run.max_batch, now {batch}) or fewer in all"
    )
    limit = "; or raise EVOLOCO_MEMORY_LIMIT" if "EVOLOCO_MEMORY_LIMIT" in source else ""
    raise RunError(
        f"this study needs {_gib(most)} of memory ({name}) but {_gib(free)} is {source}: "
        f"{fewer} (evolution.population {e.population} x {experiments} experiments: fewer "
        f"seeds, architectures or algorithms){limit}"
    )
