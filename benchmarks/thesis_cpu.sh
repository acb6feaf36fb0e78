#!/usr/bin/env bash
# The thesis design (configs/thesis.yaml: 4 algorithms x 4 architectures x 10 seeds, population
# 30, 500 steps, 1,000 generations) on the CPU's C physics, in the background of other work, in
# pieces (issue 35). The run directory is benchmarks/results/thesis_c/, committed after each piece.
#
#   bash benchmarks/thesis_cpu.sh start    a new run (refused where one exists)
#   bash benchmarks/thesis_cpu.sh resume   carry the committed run on, in the background
#   bash benchmarks/thesis_cpu.sh stop     SIGTERM; wait for the checkpoint; a line in pieces.txt
#   bash benchmarks/thesis_cpu.sh status   generation reached, s/generation, hours left
#   bash benchmarks/thesis_cpu.sh preview DIR   the report and the reproduction page of the run
#                                          as its last checkpoint holds it, made in DIR (a copy;
#                                          the run is not touched and may go on meanwhile)
#
# The run goes under `nice -n 19`, so that it takes only what other work leaves idle. It runs the
# code of the commit that started it (commit.txt), checked out as a git worktree under .thesis/
# (git-ignored), so that main can change while it goes on; tests/test_golden.py checks that newer
# code would resume it to the same bits. It writes its pid (run.pid) and log (run.log, appended
# by every piece) into the run directory; neither is committed. What a piece needs to be stopped
# (its start, its load samples) stays in .thesis/ on the machine it runs on.
#   EVOLOCO_PYTHON   the Python with evoloco's dependencies (default: .venv/bin/python)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
run=$repo/benchmarks/results/thesis_c
python=${EVOLOCO_PYTHON:-$repo/.venv/bin/python}
# fixed for the run's life (config.yaml records them; a resume takes them from there): one
# generation a device call, so that a stop waits for one generation at most; a checkpoint every 5;
# all 4,800 creatures in one batch (the same bits as 128 at a time, fewer host calls)
settings=(--set creature.impl=c --set run.chunk=1 --set run.checkpoint_every=5
  --set run.max_batch=4800)

state=$repo/.thesis  # this machine's worktrees and the piece in progress (git-ignored)
mkdir -p "$state"

die() { echo "thesis_cpu: $*" >&2; exit 1; }
running() { [ -f "$run/run.pid" ] && kill -0 "$(cat "$run/run.pid")" 2>/dev/null; }
now() { date -u +%FT%TZ; }

generation() {  # the checkpoint's generation (0 where there is none)
  if [ -f "$run/checkpoint.npz" ]; then
    PYTHONPATH=$repo "$python" -c "from pathlib import Path; from evoloco import rundir
print(rundir.checkpoint_generation(Path('$run/checkpoint.npz')))"
  else
    echo 0
  fi
}

worktree() {  # the start commit's code (commit.txt, or $1), checked out once per machine
  local commit wt
  commit=${1:-$(cat "$run/commit.txt")}
  wt=$repo/.thesis/$commit
  if [ ! -d "$wt/evoloco" ]; then
    git -C "$repo" worktree prune
    git -C "$repo" worktree add --detach "$wt" "$commit" >&2 \
      || die "cannot check out $commit, the commit that started the run (fetch it first)"
  fi
  echo "$wt"
}

launch() {  # LOG WORKTREE ARGS: evoloco ARGS in the worktree, niced, in the background -> pid
  local log=$1 wt=$2 pid
  shift 2
  (
    cd "$wt"
    # The worktree's evoloco, not the one installed in the environment. In a session of its own
    # (setsid: the same pid, this subshell leads no process group), whose scheduling group gets
    # nice 19 too: with sched_autogroup (Linux's default) a nice value counts only inside its
    # session's group, so a run niced in a group of its own would still take one core of two
    # from other sessions' work (2026-12-21: 94% of a core beside a test suite).
    exec setsid env PYTHONPATH="$wt" PYTHONUNBUFFERED=1 bash -c \
      'echo 19 >/proc/self/autogroup 2>/dev/null; exec nice -n 19 "$0" -m evoloco.cli "$@"' \
      "$python" "$@" --no-progress
  ) >>"$log" 2>&1 </dev/null &
  pid=$!
  printf '%s %s %s\n' "$(date -u +%s)" "$(generation)" "$(basename "$wt")" >"$state/piece"
  rm -f "$state/load"
  # the load average every 30 s while the piece runs (its mean goes in pieces.txt)
  (
    while kill -0 "$pid" 2>/dev/null; do
      cut -d' ' -f1 /proc/loadavg >>"$state/load"
      sleep 30
    done
  ) >/dev/null 2>&1 </dev/null &
  disown -a
  echo "$pid"
}

case "${1:-}" in
  start)
    [ -e "$run/config.yaml" ] && die "$run holds a run already: carry it on with 'resume'"
    [ -z "$(git -C "$repo" status --porcelain -- evoloco configs)" ] \
      || die "evoloco/ or configs/ has uncommitted changes: the run takes the commit's code; commit first"
    commit=$(git -C "$repo" rev-parse HEAD)
    wt=$(worktree "$commit")
    log=$state/start.log
    rm -f "$log"
    # a relative out-dir, so that config.yaml names no folder of this machine
    pid=$(launch "$log" "$wt" study thesis --out-dir ../../benchmarks/results --name thesis_c \
      "${settings[@]}")
    echo "thesis_cpu: compiling (pid $pid); the run directory appears when generation 0 starts"
    while [ ! -f "$run/config.yaml" ]; do
      kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; die "the run ended before it began"; }
      sleep 1
    done
    echo "$commit" >"$run/commit.txt"
    echo "$pid" >"$run/run.pid"
    mv "$log" "$run/run.log"  # the process writes on into it
    echo "thesis_cpu: started at ${commit:0:12} (pid $pid, log $run/run.log)"
    ;;
  resume)
    [ -f "$run/config.yaml" ] || die "no run in $run: start one with 'start'"
    running && die "the run is going already (pid $(cat "$run/run.pid"))"
    wt=$(worktree)
    # through $(...), not a redirect of the call: bash keeps a redirected caller's stdout open in
    # a saved descriptor, which the load watcher would inherit and hold to the run's end
    pid=$(launch "$run/run.log" "$wt" study --resume ../../benchmarks/results/thesis_c)
    echo "$pid" >"$run/run.pid"
    echo "thesis_cpu: resumed from generation $(generation) (pid $(cat "$run/run.pid"), log $run/run.log)"
    ;;
  stop)
    [ -f "$state/piece" ] || die "no piece was started on this machine (nothing to stop)"
    if running; then
      pid=$(cat "$run/run.pid")
      kill -TERM "$pid"
      echo "thesis_cpu: SIGTERM sent; waiting for the generation in progress and the checkpoint"
      while kill -0 "$pid" 2>/dev/null; do sleep 2; done
    fi
    read -r t0 g0 commit <"$state/piece"
    t1=$(date -u +%s)
    g1=$(generation)
    load=$(awk '{s += $1; n++} END {if (n) printf "%.2f", s / n; else print "n/a"}' \
      "$state/load" 2>/dev/null || echo n/a)
    printf '%s to %s: generations %s-%s, %s s wall, mean load %s, commit %s\n' \
      "$(date -u -d "@$t0" +%FT%TZ)" "$(date -u -d "@$t1" +%FT%TZ)" "$g0" "$g1" \
      "$((t1 - t0))" "$load" "${commit:0:12}" >>"$run/pieces.txt"
    rm -f "$state/piece" "$state/load" "$run/run.pid"
    tail -n 1 "$run/pieces.txt"
    tail -n 3 "$run/run.log"
    du -sh "$run"
    ;;
  status)
    PYTHONPATH=$repo "$python" - "$run" "$(generation)" "$(running && echo yes || echo no)" <<'EOF'
import json, re, sys
from pathlib import Path
run, checkpoint, going = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "yes"
metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()] \
    if (run / "metrics.jsonl").exists() else []
reached = metrics[-1]["generation"] if metrics else checkpoint
print(f"generation {reached} of 1000 ({'going' if going else 'stopped'}; checkpoint at {checkpoint})")
pieces = (run / "pieces.txt").read_text().splitlines() if (run / "pieces.txt").exists() else []
if pieces:
    m = re.search(r"generations (\d+)-(\d+), (\d+) s wall, mean load (\S+)", pieces[-1])
    a, b, wall, load = int(m[1]), int(m[2]), int(m[3]), m[4]
    per = f"{wall / (b - a):.1f}" if b > a else "n/a"
    print(f"last piece: {b - a} generations in {wall} s, {per} s a generation at mean load {load}")
    total = sum(int(re.search(r"(\d+) s wall", p)[1]) for p in pieces)
    print(f"{len(pieces)} pieces, {total / 3600:.2f} h of wall time in all")
# the run's own recent pace (the median of its last 10 generations, whatever else ran), then the
# run timed at idle (thesis_speed --watch), else the design timed in a process of its own
times = [b["seconds"] - a["seconds"] for a, b in zip(metrics, metrics[1:])][-10:]
if times:
    pace = sorted(times)[len(times) // 2]
    print(f"left: {(1000 - reached) * pace / 3600:.1f} h at the recent pace ({pace:.1f} s a "
          f"generation, the median of the last {len(times)})")
# the newest idle measurement: from the latest checkpoint timed (thesis_speed --from), else the
# run itself (--watch), else the design from generation 0
speed = None
for name in ("_from", "_watch", ""):
    file = run.parent / f"thesis_speed_c_cpu{name}.json"
    if file.exists():
        rows = json.loads(file.read_text())["rows"]
        row = max(rows, key=lambda r: r.get("from_generation", 0)) if name else \
            min(rows, key=lambda r: r["seconds_per_generation"])
        where = f"from generation {row['from_generation']}" if "from_generation" in row else ""
        speed = (row["seconds_per_generation"], file.name, where)
        break
if speed:
    best, name, where = speed
    print(f"left: {(1000 - reached) * best / 3600:.1f} h at the idle speed ({best:.1f} s a "
          f"generation{' ' + where if where else ''}, {name})")
EOF
    ;;
  preview)
    out=${2:-}
    [ -n "$out" ] || die "usage: bash benchmarks/thesis_cpu.sh preview DIR"
    [ -e "$out" ] && die "$out exists: name a new directory"
    [ -f "$run/checkpoint.npz" ] || die "no checkpoint in $run yet"
    mkdir -p "$out"
    # the files a report reads; the checkpoint is replaced atomically, so a copy taken while the
    # run goes on is one whole checkpoint
    cp "$run"/{checkpoint.npz,config.yaml,versions.json,metrics.jsonl} "$out/"
    for f in setup.json commit.txt pieces.txt; do [ -f "$run/$f" ] && cp "$run/$f" "$out/"; done
    PYTHONPATH=$repo nice -n 10 "$python" -m evoloco.cli report "$out"
    PYTHONPATH=$repo nice -n 10 "$python" -m evoloco.cli reproduce "$out" --out "$out/reproduction.md"
    echo "thesis_cpu: the report of generation $(generation) is in $out (summary.md, comparisons.md, reproduction.md, plots/)"
    ;;
  *)
    echo "usage: bash benchmarks/thesis_cpu.sh start|resume|stop|status|preview DIR" >&2
    exit 2
    ;;
esac
