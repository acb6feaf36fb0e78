"""The job tests/test_sharding.py runs in a subprocess with 4 forced CPU host devices.

    python tests/sharding_job.py OUT_DIR           everything below, into OUT_DIR (+ result.json)
    python tests/sharding_job.py host OUT_DIR NAME  one process of a multi-host run (JAX_* vars)

Warp, through runner.run: a reference run on 1 device ("one"); a run on 4 devices stopped at
generation 2 ("four"), whose copies resume on 1 ("four_then_1") and on 2 ("four_then_2").
Plain C (impl c): the same run on 1 and on 4 devices ("c_1", "c_4").
MJX-JAX: a study's generation 0 on 1 and on 4 devices (objectives, shardings, the collectives of
the compiled program).
XLA_FLAGS (--xla_force_host_platform_device_count) and JAX_PLATFORMS come from the caller.
"""

import json
import shutil
import sys
import types
from pathlib import Path

import jax
import numpy as np

from evoloco import config, creature, devices, logs, physics, rundir, runner, study

# 2 architectures x 3 seeds x 7 = 42 creatures: 11 per device on 4 (2 of padding)
TINY = [
    "physics.impl=warp",
    "evolution.population=7",
    "evolution.generations=4",
    "evolution.steps=10",
    "study.seeds=[0,1,2]",
    "study.architectures=[NNType0,NNType3]",
    "study.algorithms=[spann]",
    "run.chunk=2",
    "run.checkpoint_every=2",
    "run.video=false",
    "run.plots=false",
    "run.progress=false",
]


def tiny(out_dir: str, name: str, *more: str) -> config.Config:
    return config.load_config(None, [*TINY, f"run.out_dir={out_dir}", f"run.name={name}", *more])


def warp_runs(out_dir: Path) -> None:
    runner.run(tiny(out_dir, "one", "run.devices=1"))
    try:
        runner.run(tiny(out_dir, "four", "run.devices=4", "run.stop_after=2"))
    except runner.Stopped:
        pass
    for count in (1, 2):
        path = out_dir / f"four_then_{count}"
        shutil.copytree(out_dir / "four", path)
        resumed = rundir.load_run_config(path, [f"run.devices={count}", "run.stop_after=null"])
        runner.run(resumed, path, resume=True)


def c_runs(out_dir: Path) -> None:
    """Plain C (impl c): the same tiny study on 1 and on 4 devices."""
    for count in (1, 4):
        runner.run(tiny(out_dir, f"c_{count}", "physics.impl=c", f"run.devices={count}"))


def jax_study() -> dict:
    """MJX-JAX generation 0 of 2 seeds x 7 = 14 creatures (4 per device on 4, 2 of padding)."""
    cfg = types.SimpleNamespace(
        creature=creature.QuadrupedSpec(),
        physics=physics.Settings(impl="jax"),
        evolution=types.SimpleNamespace(population=7, generations=2, steps=10, num_hidden=15),
        study=types.SimpleNamespace(seeds=(0, 1), architectures=("NNType3",), algorithms=("pde",)),
        algorithms={},
    )
    out = {}
    for count in (1, 4):
        on = devices.select(count)
        compiled = study.make_study(cfg, on=on).init.lower().compile()
        state = compiled()
        leaves = jax.tree.leaves(state)
        out[count] = {
            "objectives": np.asarray(study.objectives(state)).tolist(),
            "replicated": all(x.sharding.is_fully_replicated for x in leaves),
            "devices": sorted({d.id for x in leaves for d in x.sharding.device_set}),
            "described": devices.describe(on),
            "collectives": devices.collectives(compiled.as_text()),
        }
    return out


def host(out_dir: str, name: str) -> None:
    devices.init_distributed()  # before the config's checks start JAX
    runner.run(tiny(out_dir, name))


if __name__ == "__main__":
    logs.to_stderr()  # the library's lines on stderr, as the evoloco command prints them
    if sys.argv[1] == "host":
        host(*sys.argv[2:])
    else:
        out = Path(sys.argv[1])
        warp_runs(out)
        c_runs(out)
        (out / "result.json").write_text(json.dumps({"jax": jax_study()}))
