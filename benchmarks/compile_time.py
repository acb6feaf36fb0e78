"""Wall time of `evoloco evolve` from a cold and from a warm compile cache, with a breakdown.

Two commands, each run twice in a fresh process: first with an empty cache folder
(EVOLOCO_CACHE_DIR in a new temporary folder: "cold"), then again with what the first run left
there ("cached"):
  - tiny:   evoloco evolve --population 16 --generations 3 --steps 30 --no-video
  - readme: evoloco evolve (the README's first command: configs/quick.yaml, with its video)
The breakdown is read off the command's own progress lines (each arrives with a time stamp):
import (start to the first line), set-up (the model, its home state, tracing), one entry per
compiled program (its seconds and whether it came from the cache), generation 0 and evolution,
the report (with the replay's compile), the video. Also recorded: the
process's CPU time, and the load average before and after (the machine may be shared).

  python -m benchmarks.compile_time --out benchmarks/results/compile_time_cpu.json
"""

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.throughput import header

COMMANDS = {
    "tiny": ["--population", "16", "--generations", "3", "--steps", "30", "--no-video"],
    "readme": [],
}
COMPILED = re.compile(r"compiled (?P<name>.+?) in (?P<s>[\d.]+) s(?P<note>.*)$")
EVOLVED = re.compile(r"evolved \d+ generations in (?P<s>[\d.]+) s")


def run_once(args: list[str], cache: Path, out_dir: Path, name: str) -> dict:
    """One `evoloco evolve` in a fresh process: wall and CPU seconds, and the breakdown."""
    env = dict(os.environ, EVOLOCO_CACHE_DIR=str(cache))
    for key in ("JAX_COMPILATION_CACHE_DIR", "WARP_CACHE_PATH", "EVOLOCO_COMPILE_CACHE"):
        env.pop(key, None)
    command = [sys.executable, "-m", "evoloco.cli", "evolve", *args, "--no-progress"]
    command += ["--out-dir", str(out_dir), "--name", name]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()
    start = time.perf_counter()
    proc = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    lines = [(time.perf_counter() - start, line.decode().rstrip()) for line in proc.stderr]
    if proc.wait():
        raise RuntimeError(f"{' '.join(command)} failed:\n" + "\n".join(t for _, t in lines))
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "wall_s": round(wall, 2),
        "cpu_s": round(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, 2),
        "load_before": load,
        "load_after": os.getloadavg(),
        **breakdown(lines, wall),
        "log": [f"{t:7.2f} {text}" for t, text in lines],
    }


def breakdown(lines: list[tuple[float, str]], wall: float) -> dict:
    """Seconds per stage from the progress lines [(seconds since start, line)]."""
    marks = {}
    programs = []
    for t, text in lines:
        text = text.removeprefix("evoloco: ")
        marks.setdefault("first line", t)
        if m := COMPILED.match(text):
            cached = "from the compile cache" in m["note"]
            programs.append({"program": m["name"], "s": float(m["s"]), "cached": cached})
        elif m := EVOLVED.match(text):
            marks["evolved"], evolve_s = t, float(m["s"])
        elif text.startswith("compiling: "):
            marks["compiling"] = t
        elif text.startswith("evaluating generation 0"):
            marks["generation 0"] = t
        elif text.startswith("writing the report"):
            marks["report"] = t
        elif text.startswith("rendering the video"):
            marks["video"] = t
    end_report = marks.get("video", wall)
    return {
        "import_s": round(marks["first line"], 2),
        # the model on the device, its home state (a compiled mjx.forward), generation 0 traced
        "setup_s": round(marks["compiling"] - marks["first line"], 2),
        "compile": programs,
        "compile_s": round(sum(p["s"] for p in programs), 2),
        "generation0_and_evolve_s": round(marks["evolved"] - marks["generation 0"], 2),
        "evolve_s": evolve_s,
        "report_s": round(end_report - marks["report"], 2) if "report" in marks else None,
        "video_s": round(wall - marks["video"], 2) if "video" in marks else None,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--commands", default="tiny,readme", help="of: " + ", ".join(COMMANDS))
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    result = {**header("compile_time"), "commands": {}}
    with tempfile.TemporaryDirectory(prefix="evoloco-compile-time-") as tmp:
        for name in args.commands.split(","):
            cache = Path(tmp) / f"cache-{name}"  # empty: the cold run fills it
            runs = {}
            for when in ("cold", "cached"):
                runs[when] = run_once(COMMANDS[name], cache, Path(tmp) / "runs", f"{name}-{when}")
                shown = {k: v for k, v in runs[when].items() if k not in ("log", "compile")}
                print(name, when, json.dumps(shown), flush=True)
                cmd = " ".join(["evoloco evolve", *COMMANDS[name]])
                result["commands"][name] = {"command": cmd, **runs}
                if args.out:  # after every run: a long measurement keeps what it has
                    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2) if not args.out else f"wrote {args.out}")


if __name__ == "__main__":
    main()
