#!/usr/bin/env bash
# The thesis design (configs/thesis.yaml, 1000 generations) on GPU machines, in pieces that each
# fit a device call and end by SIGTERM with a checkpoint (issue 27). After
# `bash benchmarks/gpu_stack.sh 2` (and `bash benchmarks/gpu_session.sh check`, whose choice of
# creature.deterministic in /tmp/determinism a new run takes) on a warm machine:
#   bash benchmarks/gpu_thesis.sh start 480     a new run in /tmp/runs/thesis
#   bash benchmarks/gpu_thesis.sh resume 540    every later piece while the machine is warm
#   bash benchmarks/gpu_thesis.sh carried 540   on a fresh machine: the committed run
#                                               (benchmarks/results/thesis_warp/, which travels
#                                               with the working tree) resumed
# Each piece appends its wall time to the run's pieces.txt and brings the run directory back as
# $OUT/thesis_run.tgz.part-aa, -ab, ... (15 MB parts: join with cat, then tar xzf). Commit it at
# once as benchmarks/results/thesis_warp/ (benchmarks/thesis_commit.sh).
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/cache/warp
export JAX_COMPILATION_CACHE_DIR=/tmp/cache/jax
run=/tmp/runs/thesis
case "$1" in
  start)
    det=$(cat /tmp/determinism 2>/dev/null || echo none)
    args=(study thesis --out-dir /tmp/runs --name thesis --set run.checkpoint_every=20
      --set "creature.deterministic=$det") ;;
  resume) args=(study --resume "$run") ;;
  carried)
    mkdir -p /tmp/runs && rm -rf "$run" && cp -r benchmarks/results/thesis_warp "$run"
    if ls "$run"/checkpoint.npz.part-* >/dev/null 2>&1; then
      cat "$run"/checkpoint.npz.part-* > "$run/checkpoint.npz" && rm "$run"/checkpoint.npz.part-*
    fi
    args=(study --resume "$run") ;;
  *) echo "usage: gpu_thesis.sh start|resume|carried SECONDS"; exit 2 ;;
esac
t0=$SECONDS
timeout -s TERM -k 60 "$2" python3 -m evoloco.cli "${args[@]}" --no-video --no-progress \
  >>"$OUT/thesis.log" 2>&1
rc=$?
gen=$(python3 -c "from evoloco import rundir; print(rundir.checkpoint_generation(
  rundir.Path('$run/checkpoint.npz')))")
line="$(date -u +%FT%TZ) $1 piece: rc=$rc after $((SECONDS - t0)) s, at generation $gen on \
$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1)"
echo "$line" | tee -a "$OUT/thesis.log" >>"$run/pieces.txt"
tail -n 12 "$OUT/thesis.log"
(cd "$run" && tar czf /tmp/thesis_run.tgz --exclude='*.mp4' .)
split -b 15000000 -a 2 /tmp/thesis_run.tgz "$OUT/thesis_run.tgz.part-"
ls -l "$OUT"
