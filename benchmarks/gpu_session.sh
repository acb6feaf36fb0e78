#!/usr/bin/env bash
# The GPU measurements of issues 19 and 20 in device calls after `benchmarks/gpu_warp.sh 1`
# (the machine kept warm; results and logs under $OUT):
#   a (carry .warp/xab): bash benchmarks/gpu_session.sh a   step breakdown, batch spread, latency
#   b:                   bash benchmarks/gpu_session.sh b   the same under Warp's deterministic
#                                                           mode, and the thesis design's loop
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/cache/warp
export JAX_COMPILATION_CACHE_DIR=/tmp/cache/jax
run() {  # run NAME SECONDS MODULE ARGS...: log to $OUT/NAME.log, JSON to $OUT/NAME.json
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" python3 -m "$@" --out "$OUT/$name.json" >"$OUT/$name.log" 2>&1
  echo "== $name: rc=$? in $((SECONDS - t0)) s"
  grep -v "^Module \|^Warp \|^   " "$OUT/$name.log" | tail -n 30
}
case "$1" in
  a)
    bash benchmarks/gpu_warp.sh 2 || exit 1
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
    run step_breakdown 220 benchmarks.step_breakdown --batches 30,4800 --skip-mjx
    run batch_spread 150 benchmarks.batch_spread
    run latency 140 benchmarks.latency --variants warp,warp_fused --batches 30,4800 --steps 100
    ;;
  b)
    run batch_spread_det 260 benchmarks.batch_spread --deterministic --alone 4
    run loop 170 benchmarks.loop --impl warp --shapes 30x160 --steps 500 --generations 2 --skip-evaluate
    ;;
esac
