"""Devices of a study: which ones, the mesh over them, and the flat population sharded across it.

One mesh with one axis, "pop", over the chosen devices of every process (host). Each generation
the flat population (every experiment's children) is padded to a multiple of the device count,
split into equal contiguous shards, and every device runs `rollout.episode_batches` on its own
shard inside a `jax.shard_map` (so MJX-Warp's contact buffers are sized for one device's batch);
the padding is dropped. Everything else (the algorithms' states, the history) is replicated: it is
tiny next to the simulation, and replicated it needs no communication but the all-gather of the
fitness, (N,) float32 distance and hidden units + (N,) bool failed per generation (`collectives`
reads it off a compiled program).

Across hosts: `init_distributed` calls `jax.distributed.initialize` when JAX_COORDINATOR_ADDRESS is
set (with JAX_NUM_PROCESSES and JAX_PROCESS_ID); every process then runs the same program on its
own devices, and only process 0 (`is_primary`) writes files.
"""

import functools
import os
import re
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from evoloco import physics, rollout
from evoloco.genome import Genome

AXIS = "pop"
DISTRIBUTED_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")
COLLECTIVES = ("all-gather", "all-reduce", "reduce-scatter", "all-to-all", "collective-permute")
ITEM_BYTES = {"f64": 8, "s64": 8, "u64": 8, "f32": 4, "s32": 4, "u32": 4, "f16": 2, "bf16": 2}
ITEM_BYTES.update({"s16": 2, "u16": 2, "s8": 1, "u8": 1, "pred": 1})


def init_distributed() -> bool:
    """`jax.distributed.initialize` from the environment, once, only where it asks for it.

    JAX_COORDINATOR_ADDRESS (host:port of process 0), JAX_NUM_PROCESSES and JAX_PROCESS_ID; must
    run before anything touches a JAX device. Returns whether this is a multi-process run.
    """
    address = os.environ.get("JAX_COORDINATOR_ADDRESS")
    if not address:
        return False
    if jax.distributed.is_initialized():
        return True
    try:
        num, pid = (int(os.environ[k]) for k in DISTRIBUTED_ENV[1:])
    except (KeyError, ValueError):
        raise ValueError(
            f"JAX_COORDINATOR_ADDRESS={address} is set: set JAX_NUM_PROCESSES and JAX_PROCESS_ID "
            "to integers too"
        ) from None
    jax.distributed.initialize(address, num_processes=num, process_id=pid)
    return True


def is_primary() -> bool:
    """Whether this process writes the run directory (process 0)."""
    return jax.process_index() == 0


def select(count: int | None = None) -> tuple[jax.Device, ...]:
    """The first `count` local devices of every process (None: all of them), process by process."""
    local = jax.local_devices()
    if count is None:
        count = len(local)
    if not 1 <= count <= len(local):
        kind = local[0].platform.upper()
        raise ValueError(
            f"run.devices = {count}, but this host has {len(local)} {kind} device(s); "
            f"choose 1 to {len(local)} or null for all"
        )
    by_process: dict[int, list[jax.Device]] = {}
    for d in sorted(jax.devices(), key=lambda d: (d.process_index, d.id)):
        by_process.setdefault(d.process_index, []).append(d)
    return tuple(d for p in sorted(by_process) for d in by_process[p][:count])


def describe(devices: Sequence[jax.Device]) -> str:
    """'4 devices: cpu:0 cpu:1 cpu:2 cpu:3' (the kind and, across hosts, the process count)."""
    kind = getattr(devices[0], "device_kind", devices[0].platform)
    names = " ".join(f"{d.platform}:{d.id}" for d in devices)
    hosts = len({d.process_index for d in devices})
    where = f" on {hosts} processes" if hosts > 1 else ""
    plural = "s" if len(devices) > 1 else ""
    return f"{len(devices)} device{plural}{where} ({kind}): {names}"


def make_mesh(devices: Sequence[jax.Device]) -> Mesh:
    """One-axis mesh ("pop") over `devices`."""
    return Mesh(np.asarray(devices, dtype=object), (AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def shard_size(n: int, num_devices: int) -> int:
    """Creatures per device for a flat population of n: ceil(n / devices)."""
    return -(-n // num_devices)


def place(tree, mesh: Mesh):
    """Every leaf replicated over `mesh`; leaves already so are passed through untouched.

    Across processes, host values (e.g. a checkpoint that process 0 read) come from process 0:
    the other processes may pass anything of the same shapes and dtypes.
    """
    sharding = replicated(mesh)

    def ready(x) -> bool:
        return isinstance(x, jax.Array) and x.sharding.is_equivalent_to(sharding, x.ndim)

    if all(ready(x) for x in jax.tree.leaves(tree)):
        return tree
    if jax.process_count() > 1:
        tree = multihost_utils.broadcast_one_to_all(jax.tree.map(np.asarray, tree))
    return jax.tree.map(lambda x: x if ready(x) else jax.device_put(np.asarray(x), sharding), tree)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _episode_batches(engine, population, arch, steps, max_batch):
    """rollout.episode_batches under its own jit: traced once for every program of a study that
    simulates the same shapes (generation 0 and the chunks), not once per program."""
    return rollout.episode_batches(engine, population, arch, steps, max_batch)


def evaluate_flat(
    engine: physics.Engine,
    population: Genome,
    arch: jax.Array,
    steps: int,
    max_batch: int | None,
    mesh: Mesh,
) -> rollout.Fitness:
    """Fitness of a flat population (N, ...) sharded over `mesh`, `max_batch` per device at a time.

    Called inside a jit over `mesh`. Where its home holds the batch (impl "warp") the engine
    must hold one device's batch, `rollout.batch_size(shard_size(N, mesh.size), max_batch)`. The
    population is padded by repeating its last individual; every device simulates a contiguous
    shard; the results (N,) come back replicated.
    """
    n, d = population.rho.shape[0], mesh.size
    pad = shard_size(n, d) * d - n

    def padded(x):
        return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x

    def shard(engine, population, arch):
        return _episode_batches(engine, population, arch, steps, max_batch)

    by_device = jax.shard_map(
        shard,
        mesh=mesh,
        in_specs=(PartitionSpec(), PartitionSpec(AXIS), PartitionSpec(AXIS)),
        out_specs=PartitionSpec(AXIS),
        check_vma=False,  # MJX-Warp's kernels are foreign calls without replication rules
    )
    everywhere = replicated(mesh)

    def padded_everywhere(x):
        # pinned replicated: each device then slices its own shard locally. Left free, XLA's
        # partitioner shards the padding's concatenation and moves the genomes between devices
        # (all-to-all, collective-permute) for any N that is not a multiple of the device count.
        return jax.lax.with_sharding_constraint(padded(x), everywhere)

    population, arch = jax.tree.map(padded_everywhere, (population, arch))
    fit = by_device(engine, population, arch)
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x[:n], everywhere), fit)


def collectives(hlo_text: str) -> dict[str, dict[str, int]]:
    """Collective ops in a compiled program's HLO text (`compiled.as_text()`): by op, their count
    and the bytes of their results, e.g. {"all-gather": {"count": 3, "bytes": 216}}."""
    out: dict[str, dict[str, int]] = {}
    op = re.compile(r"=\s*(\(?[^=]*?\)?)\s+(" + "|".join(COLLECTIVES) + r")(?:-start)?\(")
    for line in hlo_text.splitlines():
        m = op.search(line)
        if not m:
            continue
        size = 0
        for dtype, dims in re.findall(r"\b([a-z]+\d*)\[([\d,]*)\]", m.group(1)):
            if dtype in ITEM_BYTES:
                size += ITEM_BYTES[dtype] * int(np.prod([int(d) for d in dims.split(",") if d]))
        entry = out.setdefault(m.group(2), {"count": 0, "bytes": 0})
        entry["count"] += 1
        entry["bytes"] += size
    return out
