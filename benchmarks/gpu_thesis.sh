#!/usr/bin/env bash
# The thesis design (configs/thesis.yaml, 1000 generations) on one GPU machine in pieces that fit
# a device call (issue 21). After `benchmarks/gpu_warp.sh 1` and `2` on a warm machine:
#   bash benchmarks/gpu_thesis.sh start 540    first piece: a new run in /tmp/runs/thesis
#   bash benchmarks/gpu_thesis.sh resume 540   every later piece (the run stays in /tmp while the
#                                              machine is warm; on a fresh machine carry
#                                              shared/thesis_run and pass `carried` instead)
# Each piece ends by SIGTERM after SECONDS (a checkpoint after the chunk in flight, exit 143) or
# when the study is done, and copies the run directory's small files and checkpoint to $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/cache/warp
export JAX_COMPILATION_CACHE_DIR=/tmp/cache/jax
run=/tmp/runs/thesis
case "$1" in
  start) args=(study thesis --out-dir /tmp/runs --name thesis --set run.checkpoint_every=20) ;;
  resume) args=(study --resume "$run") ;;
  carried) mkdir -p /tmp/runs && cp -r shared/thesis_run "$run" && args=(study --resume "$run") ;;
esac
t0=$SECONDS
timeout -s TERM -k 60 "$2" python3 -m evoloco.cli "${args[@]}" --no-video --no-progress \
  >>"$OUT/thesis.log" 2>&1
echo "rc=$? after $((SECONDS - t0)) s" | tee -a "$OUT/thesis.log"
tail -n 15 "$OUT/thesis.log"
(cd "$run" && tar czf "$OUT/thesis_run.tgz" --exclude='*.mp4' .)
ls -l "$OUT"
