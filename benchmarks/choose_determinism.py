"""The GPU default of physics.deterministic, chosen from issue 28's short check.

Reads benchmarks/batch_spread.py's result (spreads under each setting) and
benchmarks/latency.py's (fused control steps under warp_fused = none, warp_fused_cc and
warp_fused_all) and applies the rule of issue 28: "all" becomes the default for Warp where it is
batch-invariant (every genome one value at all its positions, and the same values run to run)
and costs at most 15% of a control step at 4,800 worlds; else "none". Prints the setting; writes
the evidence and the verdict with --out.

  python -m benchmarks.choose_determinism batch_spread.json latency.json --out determinism.json
"""

import argparse
import json
from pathlib import Path

MAX_COST = 0.15
COST_BATCH = 4800


def invariant(spread: dict) -> bool:
    """One value per genome at every batch position, and the same batch again the same."""
    return spread["share_one_value"] == 1.0 and spread["run_to_run_identical"]


def control_ms(latency: dict, variant: str, batch: int) -> float | None:
    for row in latency["rows"]:
        if row["variant"] == variant and row["batch"] == batch and "plain" in row:
            return row["plain"]["control_ms"]
    return None


def choose(spread_result: dict, latency_result: dict) -> dict:
    """The verdict: {"setting", "why", evidence}; "all" only where it is invariant and cheap."""
    by_setting = {s["deterministic"]: s for s in spread_result.get("spreads", [])}
    base = control_ms(latency_result, "warp_fused", COST_BATCH)
    det = control_ms(latency_result, "warp_fused_all", COST_BATCH)
    out = {
        "rule": f"'all' if batch-invariant and run-to-run identical at a cost <= {MAX_COST:.0%} "
        f"of a control step at {COST_BATCH} worlds, else 'none'",
        "invariant": {k: invariant(v) for k, v in by_setting.items()},
        "control_ms_none": base,
        "control_ms_all": det,
        "cost_all": None if base is None or det is None else det / base - 1.0,
    }
    if "all" not in by_setting or out["cost_all"] is None:
        out.update(setting="none", why="'all' was not measured")
    elif not out["invariant"]["all"]:
        out.update(setting="none", why="'all' is not batch-invariant on this device")
    elif out["cost_all"] > MAX_COST:
        out.update(setting="none", why=f"'all' costs {out['cost_all']:.0%} of a control step")
    else:
        out.update(setting="all", why=f"'all' is invariant and costs {out['cost_all']:.1%}")
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spread")
    parser.add_argument("latency")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    verdict = choose(json.loads(Path(args.spread).read_text()),
                     json.loads(Path(args.latency).read_text()))  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(verdict, indent=1))
    print(verdict["setting"])
    return verdict


if __name__ == "__main__":
    main()
