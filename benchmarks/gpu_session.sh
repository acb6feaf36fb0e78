#!/usr/bin/env bash
# GPU measurements after `bash benchmarks/gpu_stack.sh 2 SITE` on a warm machine (results and
# logs into OUT, the call's output folder; the kernel and XLA caches in SITE/cache live as long
# as the machine):
#   bash benchmarks/gpu_session.sh check OUT SITE      issue 28's short check (about 5 min): batch
#                                              spread of the committed bests under deterministic
#                                              none and all, run to run; step latency at 30 and
#                                              4,800 worlds for none, contacts+constraint and all;
#                                              then the choice (benchmarks/choose_determinism.py)
#                                              in OUT/determinism.json and SITE/determinism
#   bash benchmarks/gpu_session.sh breakdown OUT SITE  the rest of issue 28: step_breakdown, the
#                                              loop
set -uo pipefail
[ $# -eq 3 ] || { echo "usage: gpu_session.sh check|breakdown OUT SITE"; exit 2; }
out=$2 site=$3
mkdir -p "$out"
export PYTHONPATH=$site/python:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=$site/cache/warp
export JAX_COMPILATION_CACHE_DIR=$site/cache/jax
run() {  # run NAME SECONDS MODULE ARGS...: log to OUT/NAME.log, JSON to OUT/NAME.json
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" python3 -m "$@" --out "$out/$name.json" >"$out/$name.log" 2>&1
  echo "== $name: rc=$? in $((SECONDS - t0)) s"
  grep -v "^Module \|^Warp \|^   " "$out/$name.log" | tail -n 20
}
case "$1" in
  check)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
    run batch_spread 200 benchmarks.batch_spread --settings none,all --alone 2 --stage-worlds 0
    run latency 170 benchmarks.latency --variants warp_fused,warp_fused_cc,warp_fused_all \
      --batches 30,4800 --steps 50
    python3 -m benchmarks.choose_determinism "$out/batch_spread.json" "$out/latency.json" \
      --out "$out/determinism.json" | tee "$site/determinism"
    ;;
  breakdown)
    run step_breakdown 220 benchmarks.step_breakdown --batches 30,4800 --skip-mjx
    run loop 170 benchmarks.loop --impl warp --shapes 30x160 --steps 500 --generations 2 \
      --skip-evaluate --deterministic "$(cat "$site/determinism" 2>/dev/null || echo none)"
    ;;
  *) echo "usage: gpu_session.sh check|breakdown OUT SITE"; exit 2 ;;
esac
