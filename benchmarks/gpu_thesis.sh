#!/usr/bin/env bash
# The thesis design (configs/thesis.yaml, 1000 generations) on GPU machines, in pieces that each
# fit a device call and end by SIGTERM with a checkpoint (issue 27). After
# `bash benchmarks/gpu_stack.sh 2 SITE` (and `bash benchmarks/gpu_session.sh check OUT SITE`, whose
# choice of physics.deterministic in SITE/determinism a new run takes) on a warm machine:
#   bash benchmarks/gpu_thesis.sh start 480 OUT SITE     a new run in SITE/runs/thesis
#   bash benchmarks/gpu_thesis.sh resume 540 OUT SITE    every later piece while the machine is warm
#   bash benchmarks/gpu_thesis.sh carried 540 OUT SITE   on a fresh machine: the committed run
#                                               (benchmarks/results/thesis_warp/, which travels
#                                               with the working tree) resumed
# Each piece appends its wall time to the run's pieces.txt and brings the run directory back into
# OUT, the call's output folder, as OUT/thesis_run.tgz.part-aa, -ab, ... (15 MB parts: join with
# cat, then tar xzf). Commit it at once as benchmarks/results/thesis_warp/
# (benchmarks/thesis_commit.sh).
set -uo pipefail
usage="usage: gpu_thesis.sh start|resume|carried SECONDS OUT SITE"
[ $# -eq 4 ] || { echo "$usage"; exit 2; }
out=$3 site=$4
mkdir -p "$out"
export PYTHONPATH=$site/python:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=$site/cache/warp
export JAX_COMPILATION_CACHE_DIR=$site/cache/jax
run=$site/runs/thesis
case "$1" in
  start)
    det=$(cat "$site/determinism" 2>/dev/null || echo none)
    args=(study thesis --out-dir "$site/runs" --name thesis --set run.checkpoint_every=20
      --set "physics.deterministic=$det") ;;
  resume) args=(study --resume "$run") ;;
  carried)
    mkdir -p "$site/runs" && rm -rf "$run" && cp -r benchmarks/results/thesis_warp "$run"
    if ls "$run"/checkpoint.npz.part-* >/dev/null 2>&1; then
      cat "$run"/checkpoint.npz.part-* > "$run/checkpoint.npz" && rm "$run"/checkpoint.npz.part-*
    fi
    args=(study --resume "$run") ;;
  *) echo "$usage"; exit 2 ;;
esac
t0=$SECONDS
timeout -s TERM -k 60 "$2" python3 -m evoloco.cli "${args[@]}" --no-video --no-progress \
  >>"$out/thesis.log" 2>&1
rc=$?
gen=$(python3 -c "from evoloco import rundir; print(rundir.checkpoint_generation(
  rundir.Path('$run/checkpoint.npz')))")
line="$(date -u +%FT%TZ) $1 piece: rc=$rc after $((SECONDS - t0)) s, at generation $gen on \
$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1)"
echo "$line" | tee -a "$out/thesis.log" >>"$run/pieces.txt"
tail -n 12 "$out/thesis.log"
tgz=$(mktemp --suffix=.tgz)
(cd "$run" && tar czf "$tgz" --exclude='*.mp4' .)
split -b 15000000 -a 2 "$tgz" "$out/thesis_run.tgz.part-" && rm -f "$tgz"
ls -l "$out"
