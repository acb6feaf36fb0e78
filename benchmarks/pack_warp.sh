#!/usr/bin/env bash
# Pack the 4.1 stack (mujoco, mujoco-core, mujoco-mjx 4.1.0, trimesh, warp-lang 1.19.0) for a GPU
# machine with Python 3.12, jax preinstalled and no registry, that takes at most 64 MiB per call
# (../shared/GPU.md, benchmarks/NOTES.md "The 4.1 stack on a GPU"). Everything goes into one
# tar.xz of what pip would install, without warp's CPU backend, examples and tests and without
# MJX's test data, split into two parts (44 MB and about 42 MB: DEST/xaa, DEST/xab; each with the
# working tree, the CPU thesis run's checkpoint of 6-12 MB included, under the 64 MiB a call
# carries) and its sha256 (DEST/sha256). Each device call carries one part (benchmarks/gpu_stack.sh joins and
# unpacks them; it reads them from .stack/). DEST must be git-ignored (.git/info/exclude or
# .gitignore). Run from the repository root:
#   bash benchmarks/pack_warp.sh .stack
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: pack_warp.sh DEST (the parts' folder, e.g. .stack)"; exit 2; }
dest=$1
py=(--no-deps --only-binary=:all: --python-version 3.12 --implementation cp
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
tmp=$(mktemp -d)
python3 -m pip download -q "${py[@]}" -d "$tmp/whl" \
  mujoco==4.1.0 mujoco-core==4.1.0 mujoco-mjx==4.1.0 trimesh==5.2.5 warp-lang==1.19.0
mkdir "$tmp/site"
for w in "$tmp"/whl/*.whl; do unzip -q -o "$w" -d "$tmp/site"; done
rm -rf "$tmp"/site/warp/examples "$tmp"/site/warp/tests "$tmp"/site/warp/bin/warp-clang.so \
  "$tmp"/site/mujoco/mjx/test_data
rm -rf "$dest" && mkdir -p "$dest"
tar cf - -C "$tmp/site" . | xz -9e -T0 > "$tmp/stack.tar.xz"
sha256sum "$tmp/stack.tar.xz" | cut -d' ' -f1 > "$dest/sha256"
split -b 44000000 "$tmp/stack.tar.xz" "$dest/x"
rm -rf "$tmp"
ls -l "$dest"
