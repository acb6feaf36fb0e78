"""The optimised HLO instructions of `rollout.evaluate`'s program (source locations stripped), to
show that two source trees compile the same program:

  PYTHONPATH=BEFORE python -m benchmarks.program_text --impl jax --out before.txt
  PYTHONPATH=. python -m benchmarks.program_text --impl jax --out after.txt
  cmp before.txt after.txt

(BEFORE: the other source tree; without --out the text goes to stdout.)
"""

import argparse
import re
from pathlib import Path

import jax
import jax.numpy as jnp

from evoloco import genome, physics, rollout

OP = re.compile(r"^\s*(ROOT )?%?[\w.-]+ = ")


def program_text(impl: str, batch: int, steps: int) -> str:
    """evaluate's compiled program for `impl` as its HLO instruction lines, without metadata."""
    engine = physics.prepare(*rollout.options(impl=impl), batch)
    pop = genome.init_population(jax.random.key(0), batch)
    arch = jnp.full((batch,), 3, jnp.int32)
    text = rollout._evaluate_jit.lower(engine, pop, arch, steps, batch).compile().as_text()
    lines = [ln for ln in text.splitlines() if OP.match(ln)]
    return "\n".join(re.sub(r",? ?(metadata=\{[^}]*\}|stack_frame_id=\d+)", "", ln) for ln in lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impl", default="jax")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--out", default=None, help="the text file (default: stdout)")
    args = parser.parse_args(argv)
    text = program_text(args.impl, args.batch, args.steps)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
