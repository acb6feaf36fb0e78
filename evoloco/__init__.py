"""evoloco: Pareto neuroevolution of quadruped locomotion controllers on MuJoCo, vectorised in JAX
(J. Teo's 2003 thesis, chapter 3, rebuilt).

The top-level names, each loaded on first use, so that `import evoloco` imports neither JAX nor
MuJoCo (the command line parses its arguments before they load):

- `load_config(path_or_name, overrides)`, `Config`, `ConfigError`: a study's validated config
  (evoloco.config);
- `make_evaluator(config, architecture)`: the study's evaluation of one population as a pure,
  jittable `evaluate(population) -> (objectives, failed)` (evoloco.api);
- `run(config)`: a whole study as the command line runs it, returning its saved results
  (evoloco.api);
- `load_results(run_dir)`, `RunResults`: a run directory read back (evoloco.rundir);
- `Progress`, `TensorBoard`: what a run's metrics callbacks receive, and one that writes
  TensorBoard event files (evoloco.logs).

The building blocks live in their modules (docs/architecture.md): `creature`, `genome`,
`controllers`, `rollout`, `pareto`, `stats`, `algorithms`, `study`. docs/api.md shows an
evolution loop in ten lines.
"""

import importlib
import importlib.metadata
from typing import Any

try:
    __version__ = importlib.metadata.version("evoloco")
except importlib.metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"

_LAZY = {
    "load_config": "config",
    "Config": "config",
    "ConfigError": "config",
    "make_evaluator": "api",
    "run": "api",
    "load_results": "rundir",
    "RunResults": "rundir",
    "Progress": "logs",
    "TensorBoard": "logs",
}
"""{name: the evoloco module it comes from}"""

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    """A top-level name of _LAZY, imported from its module on first use (PEP 562)."""
    if name not in _LAZY:
        raise AttributeError(f"module 'evoloco' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"evoloco.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
