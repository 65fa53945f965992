#!/usr/bin/env bash
# Sharding equals one run, on a fresh random matrix: rendered scenes (2–4 cameras, 30–90 frames, 2–6
# people, an occluder) cut into chunks of 7–40 frames; the single run against chunks + merge
# (tracklets, MOT files, descriptors byte for byte). Seeds from the clock, printed: rerun one with
# `benches/shard_identity.sh FIRST_SEED`. Usage: benches/shard_identity.sh [FIRST_SEED] (troupe on PATH)
set -euo pipefail
base=${1:-$(( $(date +%s) % 100000 ))}
for i in 0 1 2 3 4; do
  seed=$((base + i)); RANDOM=$seed
  cams=$((2 + RANDOM % 3)); frames=$((30 + RANDOM % 61)); people=$((2 + RANDOM % 5)); cf=$((7 + RANDOM % 34))
  d=${TMPDIR:-/tmp}/troupe-shard-identity/s$seed; rm -rf $d
  troupe synth $d/scene --render --people $people --bystanders 1 --cams $cams --frames $frames --seed $seed --occluders 1 > /dev/null
  troupe run $d/scene --stages tracklets,describe --out $d/single > /dev/null 2>&1
  troupe plan $d/scene --shards $d/chunks --out $d/merged --chunk-frames $cf --cpus-per-chunk 1 > $d/plan.txt
  n=$(($(wc -l < $d/plan.txt) - 1))
  head -n $n $d/plan.txt | while read -r line; do eval "$line" > /dev/null 2>&1; done
  tail -1 $d/plan.txt | sh > /dev/null 2>&1
  same=yes
  cmp -s $d/single/tracklets.csv $d/merged/tracklets.csv || same=no
  diff -rq $d/single/tracks/tracklets $d/merged/tracks/tracklets > /dev/null || same=no
  cmp -s $d/single/descriptors/pretrained.npy $d/merged/descriptors/pretrained.npy || same=no
  cmp -s $d/single/descriptors/index.csv $d/merged/descriptors/index.csv || same=no
  echo "seed $seed: $cams cams x $frames frames, $people people, chunks of $cf frames ($n chunks): identical=$same tracklets.csv rows=$(($(wc -l < $d/single/tracklets.csv)-1))"
done
