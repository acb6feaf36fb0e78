"""Wall time of the README's Python snippet, as a user runs it: a fresh Python process, first
with an empty JAX compilation cache (everything compiles), then again with the cache it filled.

  python -m benchmarks.readme_snippet --out benchmarks/results/readme_snippet_cpu.json
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.throughput import header

README = Path(__file__).resolve().parent.parent / "README.md"


def snippet(readme: Path = README) -> str:
    """The README's one ```python block."""
    (code,) = re.findall(r"^```python\n(.*?)^```", readme.read_text(), re.S | re.M)
    return code


def run_once(code: str, cache: str) -> dict:
    """Wall seconds of `python -c code` with JAX's persistent cache in `cache`, and the load."""
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=cache)
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1])
    return {
        "wall_s": wall,
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
        "stdout": proc.stdout.strip().splitlines(),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    code = snippet()
    with tempfile.TemporaryDirectory(prefix="readme-snippet-jax-") as cache:
        cold = run_once(code, cache)
        warm = run_once(code, cache)
    result = header("readme_snippet") | {"snippet": code, "cold": cold, "warm": warm}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"cold {cold['wall_s']:.1f} s, warm {warm['wall_s']:.1f} s -> {args.out}")


if __name__ == "__main__":
    main()
