"""The registry: the algorithms by the names configs use, and `lookup` (evosax strategies too)."""

import difflib
import importlib
from typing import Any

from evoloco.algorithms.base import AlgorithmEntry
from evoloco.algorithms.baselines import Gde3Options, Nsga2Options, gde3, nsga2
from evoloco.algorithms.de import (
    PdeOptions,
    SdeOptions,
    SpannOptions,
    WeightedSumOptions,
    pde,
    sde,
    spann,
    weighted_sum,
)

THESIS_ALGORITHMS = ("spann", "pde", "sde", "weighted_sum")
"""The thesis's algorithms: a study's default."""

ALGORITHMS: dict[str, AlgorithmEntry] = {
    "spann": AlgorithmEntry(SpannOptions, spann),
    "pde": AlgorithmEntry(PdeOptions, pde),
    "sde": AlgorithmEntry(SdeOptions, sde),
    "weighted_sum": AlgorithmEntry(WeightedSumOptions, weighted_sum),
    "nsga2": AlgorithmEntry(Nsga2Options, nsga2),
    "gde3": AlgorithmEntry(Gde3Options, gde3),
}
"""The built-in algorithms, by the names configs use (the one place they are defined)."""

EVOSAX_PREFIX = "evosax."
EVOSAX_INSTALL = "pip install -e '.[evosax]' (a checkout) or pip install 'evoloco[evosax]'"


def _evosax_strategies() -> Any:
    """evoloco.algorithms.evosax_strategies: evosax is an optional, heavy dependency, so its
    module is imported only when a strategy is asked for (it imports only the shared shapes)."""
    return importlib.import_module("evoloco.algorithms.evosax_strategies")


def evosax_names() -> tuple[str, ...] | None:
    """ "evosax.<strategy>" of every strategy evoloco runs; None where evosax is not installed."""
    try:
        strategies = _evosax_strategies()
    except ModuleNotFoundError:
        return None
    return tuple(EVOSAX_PREFIX + s for s in strategies.STRATEGIES)


def unknown_algorithm(name: str) -> ValueError:
    """The error for a name `lookup` does not know: the closest name and every allowed one (the
    evosax strategies where evosax is installed, else how to install it)."""
    evosax = evosax_names()
    known = (*ALGORITHMS, *(evosax or ()))
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    more = "" if evosax else f" (and evosax.<strategy> with evosax: {EVOSAX_INSTALL})"
    return ValueError(f"unknown algorithm {name!r}.{hint} Allowed: {', '.join(known)}{more}")


def lookup(name: str) -> AlgorithmEntry:
    """The entry of a built-in algorithm, or of "evosax.<strategy>" (`evosax_strategies`)."""
    if name in ALGORITHMS:
        return ALGORITHMS[name]
    if not name.startswith(EVOSAX_PREFIX):
        raise unknown_algorithm(name)
    try:
        strategies = _evosax_strategies()
    except ModuleNotFoundError as err:
        raise ValueError(
            f"algorithm {name!r} needs evosax ({err.name} is missing): {EVOSAX_INSTALL}"
        ) from None
    strategy = name[len(EVOSAX_PREFIX) :]
    if strategy not in strategies.STRATEGIES:
        raise unknown_algorithm(name)
    return strategies.STRATEGIES[strategy]
