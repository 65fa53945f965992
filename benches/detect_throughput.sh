#!/usr/bin/env bash
# MoveNet throughput, troupe detect vs the Python onnxruntime session, same frames, same threads,
# (troupe: one single-threaded session per thread; Python: one session with that many threads),
# alternated (the machine is shared and noisy: compare the ratio within one run).
# Usage: benches/detect_throughput.sh [SCENE] [MODEL] [ROUNDS]   (defaults: TROUPE_TEST_DATA / TROUPE_MODELS)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
scene=${1:-$TROUPE_TEST_DATA/pose2sim_demo_multiperson}
model=${2:-$TROUPE_MODELS/movenet_multipose_lightning.onnx}
rounds=${3:-3}
threads=$(nproc)
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for r in $(seq "$rounds"); do
  py=$(python3 benches/movenet_python.py "$model" "$scene"/videos/*.mp4 --threads "$threads" | python3 -c 'import json,sys;print(json.load(sys.stdin)["fps"])')
  rm -rf "$out/troupe"
  rs=$("$TROUPE_BIN" detect "$scene" --out "$out/troupe" --pose-model "$model" --workers "$threads" --threads 1 --input 256x448 2>&1 \
    | sed -n 's/.*(\([0-9.]*\) frames\/s).*/\1/p')
  [ -n "$rs" ] || { echo "troupe detect failed (is $TROUPE_BIN built?)" >&2; exit 1; }
  echo "round $r: python ${py} fps, troupe ${rs} fps, ratio $(python3 -c "print(round($rs/$py,2))")"
done
