#!/usr/bin/env bash
# Unpack a thesis piece that came back from the GPU machine (benchmarks/gpu_thesis.sh) into DEST,
# benchmarks/results/thesis_warp/ for the run directory that travels with the working tree to the
# next machine: checkpoint.npz split in 15 MB parts where it is larger (the device's limit on a
# file that comes back), history.json left out (history.npz holds it).
#   bash benchmarks/thesis_commit.sh FILES benchmarks/results/thesis_warp
# FILES: the folder the call's files came back into (its files_at).
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: thesis_commit.sh FILES DEST"; exit 2; }
from=$1
dest=$2
tmp=$(mktemp -d)
cat "$from"/thesis_run.tgz.part-* | tar xzf - -C "$tmp"
rm -f "$tmp/history.json"
if [ -f "$tmp/checkpoint.npz" ] && [ "$(stat -c %s "$tmp/checkpoint.npz")" -gt 15000000 ]; then
  split -b 15000000 -a 2 "$tmp/checkpoint.npz" "$tmp/checkpoint.npz.part-" && rm "$tmp/checkpoint.npz"
fi
rm -rf "$dest" && mv "$tmp" "$dest"
cp "$from/thesis.log" "$dest/device_log.txt" 2>/dev/null || true
du -sh "$dest"; ls -l "$dest"
