"""What the tests of evoloco.findings share (tests/test_reproduction.py,
test_reproduction_provenance.py): the thesis design's axes, and `make_run`, a Run of that design
made from constructed arrays instead of a run directory."""

from pathlib import Path

import numpy as np

from evoloco import provenance
from evoloco.findings import runs

ALGS = ("spann", "pde", "sde", "weighted_sum")
ARCHS = ("NNType0", "NNType1", "NNType2", "NNType3")
SEEDS = tuple(range(10))
SHAPE = (len(ALGS), len(ARCHS), len(SEEDS))


def make_run(best_f1=None, history=None, front_f2=None, population=30, generations=1000, **kw):
    """A Run of the thesis design (unless told otherwise) from constructed arrays."""
    return runs.Run(
        path=Path("constructed"),
        algorithms=kw.pop("algorithms", ALGS),
        architectures=ARCHS,
        seeds=kw.pop("seeds", SEEDS),
        population=population,
        generations=generations,
        planned=kw.pop("planned", generations),
        steps=kw.pop("steps", 500),
        num_hidden=15,
        device="cpu x1",
        version=provenance.Version("0" * 40, len(provenance.ALGORITHM_CHANGES)),
        best_f1=np.full(SHAPE, 0.1) if best_f1 is None else best_f1,
        front_f1=None,
        front_f2=front_f2,
        history=history,
        replayed=kw.pop("replayed", None),
        config=None,
        partial=kw.pop("partial", False),
    )
