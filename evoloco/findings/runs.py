"""The one run model of the findings: what a run directory holds, checked before it is read.

    load_run(path)         a finished run, a stopped one (its checkpoint: Run.partial), or one
                           that kept only best_genomes.npz and fronts.json
    from_results(res)      the same from a report's RunResults (evoloco.report)
    load_sweep(parent)     the points of a population sweep
    load_replay_c(path)    a benchmarks/replay_c.py result

Before anything is read, the run's setup is checked (`check_setup`: its config.yaml against the
experiment its checkpoint was made for) and its versions.json must be a JSON object; each failure
is one line (FindingsError). Fronts are what the run kept: the history's front fields hold the
generations of `run.fronts_every` (front_generation), and the last is the final front.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from evoloco import provenance, replay, rundir
from evoloco.config import Config
from evoloco.provenance import Version

BASE_ARCH = "NNType0"  # the chapter's baseline architecture (section 3.5.1)
MAIN = "spann"  # the algorithm the claims are about
REPLAY_RTOL = 1e-5  # replayed and recorded f1 within this relative difference are the same
THESIS_DESIGN = {"population": 30, "generations": 1000, "steps": 500, "seeds": 10}


class FindingsError(rundir.RunDirError):
    """Data the findings cannot be made from, or runs that may not be reported together."""


class Run(NamedTuple):
    """What a run directory holds. best_f1: (A, T, S) as evolution recorded it; front_f1,
    front_f2: the final fronts (A, T, S, K), NaN-padded; history: fields (G, A, T, S[, N]) (the
    front fields on the kept generations' axis), None for a run that kept only its best genomes;
    replayed: replayed.json's rows, None where the report made none."""

    path: Path
    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]
    population: int
    generations: int  # the last generation held
    planned: int  # the generations the config asks for
    steps: int
    num_hidden: int
    device: str
    version: Version
    best_f1: np.ndarray
    front_f1: np.ndarray | None
    front_f2: np.ndarray | None
    history: dict[str, np.ndarray] | None
    replayed: list[dict] | None
    config: Config
    partial: bool = False  # a stopped run: what its checkpoint holds

    def index(self, algorithm: str | None = None, architecture: str | None = None) -> tuple:
        a = self.algorithms.index(algorithm) if algorithm else slice(None)
        t = self.architectures.index(architecture) if architecture else slice(None)
        return a, t

    def design(self) -> str:
        gens = f"{self.generations} generations"
        if self.partial:
            gens = f"{self.generations} of {self.planned} generations (partial)"
        return (
            f"{' '.join(self.algorithms)} x {' '.join(self.architectures)} x {len(self.seeds)} "
            f"seeds, population {self.population}, {gens}, {self.steps} steps"
        )

    def is_thesis_design(self) -> bool:
        """The thesis's design, run to its end."""
        return (
            self.population == THESIS_DESIGN["population"]
            and self.generations >= THESIS_DESIGN["generations"]
            and self.steps == THESIS_DESIGN["steps"]
            and len(self.seeds) >= THESIS_DESIGN["seeds"]
        )

    def replayed_f1(self) -> np.ndarray | None:
        """replayed.json's f1 as (A, T, S) (NaN where it has none), None without it."""
        if self.replayed is None:
            return None
        f1 = np.full(self.best_f1.shape, np.nan)
        for r in self.replayed:
            a, t = self.index(r["algorithm"], r["architecture"])
            f1[a, t, self.seeds.index(r["seed"])] = r["replayed"]
        return f1

    def claim_f1(self) -> tuple[np.ndarray, str]:
        """The best f1 the claims rest on, and which: the replayed f1 where a best genome
        replayed alone misses its recorded f1 (the device is not batch-invariant), else the
        recorded."""
        again = self.replayed_f1()
        if again is None or np.isnan(again).any():
            return self.best_f1, "recorded"
        if np.allclose(again, self.best_f1, rtol=REPLAY_RTOL, atol=1e-9):
            return self.best_f1, "recorded"
        return again, "replayed"


def check_setup(path: Path, config: Config) -> None:
    """FindingsError if the run's config.yaml gives another experiment than the run was made
    for (the one place that asks; rundir says how it knows)."""
    try:
        rundir.verify_setup(path, config)
    except rundir.RunDirError as err:
        raise FindingsError(str(err)) from None


def read_versions(path: Path) -> dict[str, Any]:
    """The run's versions.json, FindingsError in one line if it is missing or not an object."""
    file = path / rundir.VERSIONS
    if not file.is_file():
        raise FindingsError(f"{path} is not a run directory (no {rundir.VERSIONS})")
    try:
        versions = json.loads(file.read_text())
    except (OSError, ValueError) as err:
        raise FindingsError(
            f"{file} is not readable JSON ({type(err).__name__}); restore it from the run's copy"
        ) from None
    if not isinstance(versions, dict):
        raise FindingsError(f"{file} holds a {type(versions).__name__}, not the run's versions")
    return versions


def _device(versions: dict[str, Any]) -> str:
    device = versions.get("device")
    device = device if isinstance(device, dict) else {}
    return f"{device.get('kind', '?')} x{device.get('count', '?')}"


def _fronts(records: list[dict], algs, archs, seeds) -> tuple[np.ndarray, np.ndarray]:
    """fronts.json's records as (A, T, S, K) f1 and f2, NaN-padded."""
    k = max(len(r["front"]) for r in records)
    f1 = np.full((len(algs), len(archs), len(seeds), k), np.nan)
    f2 = f1.copy()
    for r in records:
        i = (algs.index(r["algorithm"]), archs.index(r["architecture"]), seeds.index(r["seed"]))
        for j, point in enumerate(r["front"]):
            f1[i + (j,)], f2[i + (j,)] = point["distance"], point["hidden"]
    return f1, f2


def _replayed(path: Path) -> list[dict] | None:
    file = path / replay.FILE
    if not file.is_file():
        return None
    try:
        rows = json.loads(file.read_text())
        keys = ("algorithm", "architecture", "seed", "recorded", "replayed")
        return [{k: r[k] for k in keys} for r in rows]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise FindingsError(
            f"{file} is not a report's replay ({err}); `evoloco report` remakes it"
        ) from None


def from_results(res: rundir.RunResults, versions: dict[str, Any]) -> Run:
    """A Run from a report's results (finished or partial) and the run's versions.json."""
    h = res.history
    best = res.final_best()
    return Run(
        path=res.run_dir,
        algorithms=tuple(res.algorithms),
        architectures=tuple(res.architectures),
        seeds=tuple(int(s) for s in res.seeds),
        population=res.config.evolution.population,
        generations=int(h["generation"][-1]),
        planned=res.config.evolution.generations,
        steps=res.config.evolution.steps,
        num_hidden=res.config.evolution.num_hidden,
        device=_device(versions),
        version=provenance.algorithm_version(versions.get("evoloco_commit")),
        best_f1=np.asarray(best, np.float64),
        front_f1=np.asarray(h["front_distance"][-1], np.float64),
        front_f2=np.asarray(h["front_hidden"][-1], np.float64),
        history=h,
        replayed=_replayed(res.run_dir),
        config=res.config,
        partial=res.partial,
    )


def load_run(path: str | Path) -> Run:
    """A finished or stopped run, or one that kept only best_genomes.npz and fronts.json."""
    path = Path(path)
    versions = read_versions(path)
    config = rundir.load_run_config(path)
    check_setup(path, config)
    if rundir.is_finished(path) or (path / rundir.CHECKPOINT).is_file():
        return from_results(rundir.load_results(path, config), versions)
    if not (path / rundir.BEST_GENOMES).is_file():
        raise FindingsError(
            f"{path} has neither {rundir.HISTORY}, {rundir.CHECKPOINT} nor {rundir.BEST_GENOMES}"
        )
    best = rundir.read_npz(path / rundir.BEST_GENOMES)
    algs = [str(a) for a in best["axis_algorithms"]]
    archs = [str(a) for a in best["axis_architectures"]]
    seeds = [int(s) for s in best["axis_seeds"]]
    generations, front_f1, front_f2 = config.evolution.generations, None, None
    if (path / rundir.FRONTS).is_file():
        records = json.loads((path / rundir.FRONTS).read_text())
        generations = int(records[0]["generation"])
        front_f1, front_f2 = _fronts(records, algs, archs, seeds)
    return Run(
        path=path,
        algorithms=tuple(algs),
        architectures=tuple(archs),
        seeds=tuple(seeds),
        population=config.evolution.population,
        generations=generations,
        planned=config.evolution.generations,
        steps=config.evolution.steps,
        num_hidden=config.evolution.num_hidden,
        device=_device(versions),
        version=provenance.algorithm_version(versions.get("evoloco_commit")),
        best_f1=best["distance"].astype(np.float64),
        front_f1=front_f1,
        front_f2=front_f2,
        history=None,
        replayed=_replayed(path),
        config=config,
    )


def load_sweep(parent: str | Path) -> list[Run]:
    """The points of a population sweep, by population; FindingsError unless they differ in
    evolution.population alone."""
    parent = Path(parent)
    if not rundir.is_sweep(parent):
        raise FindingsError(f"{parent} is not a sweep (no {rundir.SWEEP})")
    runs = sorted((load_run(parent / p) for p in rundir.sweep_points(parent)), key=_population)
    for r in runs[1:]:
        if _design_but_population(r) != _design_but_population(runs[0]):
            raise FindingsError(f"{r.path} differs from {runs[0].path} in more than the population")
    return runs


def _design_but_population(run: Run) -> tuple:
    """What must agree between the points of a population sweep."""
    return run.algorithms, run.architectures, run.seeds, run.generations, run.steps, run.num_hidden


def _population(run: Run) -> int:
    return run.population


def check_versions(runs: Sequence[Run], mix: bool, hint: str) -> None:
    """FindingsError naming the versions if `runs` are not all of runs[0]'s, unless `mix`."""
    other = [r for r in runs[1:] if not r.version.same(runs[0].version)]
    if other and not mix:
        names = "; ".join(f"{r.path} of {r.version.commit}, {r.version.label()}" for r in other)
        raise FindingsError(
            f"different algorithm versions: {runs[0].path} of {runs[0].version.commit}, "
            f"{runs[0].version.label()}; {names}. {hint}"
        )


class Replay(NamedTuple):
    """Best genomes of the run at `run` simulated again: rows {algorithm, architecture, seed,
    recorded, replayed}."""

    how: str
    path: Path
    rows: list[dict]
    run: Path


def load_replay_c(path: str | Path) -> Replay:
    """A benchmarks/replay_c.py result (plain MuJoCo in C, float64); its `run` names the run."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        rows = [dict(r, recorded=r["recorded_f1"], replayed=r["c_f1"]) for r in data["rows"]]
        how = f"in plain MuJoCo (C, float64), `{data['command']}`, {data['device']}"
        return Replay(how, path, rows, Path(data["run"]))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise FindingsError(f"{path} is not a benchmarks/replay_c.py result: {err}") from None


def replays(run: Run, replay_c: Sequence[Replay]) -> list[Replay]:
    """The run's replayed.json (`evoloco report`: each best genome alone, on the run's device)
    and the replay_c results that name the run."""
    out = []
    if run.replayed is not None:
        how = f"alone, by `evoloco report`, on the run's device ({run.device})"
        out.append(Replay(how, run.path / replay.FILE, run.replayed, run.path))
    return out + [r for r in replay_c if r.run == run.path]
