"""The `evoloco` command run as a user runs it: a subprocess of this Python (tests/test_cli.py,
test_cli_runs.py and test_faults.py share it)."""

import subprocess
import sys


def evoloco(args, env, cwd, timeout=900, **kw) -> subprocess.CompletedProcess:
    """`python -m evoloco.cli ARGS` in `cwd` with `env`, its output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "evoloco.cli", *map(str, args)],
        env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout, **kw,
    )  # fmt: skip
