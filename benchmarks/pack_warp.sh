#!/usr/bin/env bash
# Pack warp-lang 1.18.0 and the MuJoCo wheels for a GPU machine without registry access that
# takes at most 64 MiB per call (see benchmarks/NOTES.md, "MJX-Warp on a GPU"). Parts of 40 MB: the
# first call carries .whlmin and xaa beside the working tree (about 3 MB) with room to spare.
#   .whlmin/        mujoco, mujoco-core, mujoco-mjx, trimesh for Python 3.12 (18 MB)
#   .warp/xaa, xab  warp without its CPU backend, examples and tests, as one tar.xz in two parts
# Both folders must be git-ignored (.git/info/exclude). Run from the repository root.
set -euo pipefail
py=(--no-deps --only-binary=:all: --python-version 3.12 --implementation cp
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
python3 -m pip download -q "${py[@]}" -d .whlmin \
  mujoco==4.0.1 mujoco-core==4.0.1 mujoco-mjx==3.17.0 trimesh
tmp=$(mktemp -d)
python3 -m pip download -q "${py[@]}" -d "$tmp" warp-lang==1.18.0
(cd "$tmp" && unzip -q warp_lang-*.whl && rm -rf warp/examples warp/tests warp/bin/warp-clang.so)
mkdir -p .warp
tar cf - -C "$tmp" warp warp_lang-1.18.0.dist-info | xz -9e -T0 > "$tmp/warp.tar.xz"
split -b 40000000 "$tmp/warp.tar.xz" .warp/x
rm -rf "$tmp"
ls -l .whlmin .warp
