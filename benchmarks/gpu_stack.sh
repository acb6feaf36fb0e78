#!/usr/bin/env bash
# The 4.1 stack (benchmarks/pack_warp.sh: mujoco, mujoco-mjx 4.1.0, warp-lang 1.19.0 as one
# tar.xz in two parts) onto a GPU machine with jax preinstalled and no registry, in two device
# calls with the machine kept warm, into SITE (a folder that outlives the call there, e.g. ~/gpu;
# the packages go to SITE/python, which benchmarks/gpu_session.sh and gpu_thesis.sh put first on
# PYTHONPATH):
#   call 1 (carry .stack/xaa):               bash benchmarks/gpu_stack.sh 1 SITE
#   call 2 (carry .stack/xab .stack/sha256): bash benchmarks/gpu_stack.sh 2 SITE && <the work>
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: gpu_stack.sh 1|2 SITE"; exit 2; }
site=$2
export PYTHONPATH=$site/python:$PWD
case "$1" in
  1)
    mkdir -p "$site/parts" && cp .stack/xaa "$site/parts/"
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
    ;;
  2)
    if [ ! -d "$site/python/warp" ]; then
      sum=$(cat "$site/parts/xaa" .stack/xab | sha256sum | cut -d' ' -f1)
      [ "$sum" = "$(cat .stack/sha256)" ] || { echo "stack parts: sha256 $sum differs"; exit 1; }
      mkdir -p "$site/python" && cat "$site/parts/xaa" .stack/xab | xz -dc | tar x -C "$site/python"
    fi
    python3 -c "import jax, mujoco, warp; from mujoco import mjx; warp.init(); \
print('jax', jax.__version__, jax.devices()[0].device_kind, '| mujoco', mujoco.__version__, \
'| warp', warp.__version__)"
    ;;
  *) echo "usage: gpu_stack.sh 1|2 SITE"; exit 2 ;;
esac
