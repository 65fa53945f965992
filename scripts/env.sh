# Sourced by the scripts: where the onnxruntime shared library of the pip wheel is.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
  ort_dir=$(python3 -c 'import onnxruntime,os;print(os.path.dirname(onnxruntime.__file__))' 2>/dev/null || true)
  if [ -n "$ort_dir" ]; then
    ORT_DYLIB_PATH=$(ls "$ort_dir"/capi/libonnxruntime.so.* 2>/dev/null | head -n 1)
    export ORT_DYLIB_PATH
  fi
fi
# cargo's target folder (CARGO_TARGET_DIR, a config's build.target-dir, or ./target)
if [ -z "${CARGO_TARGET_DIR:-}" ]; then
  target_dir=$(cargo metadata --format-version 1 --no-deps 2>/dev/null \
    | python3 -c 'import json,sys;print(json.load(sys.stdin)["target_directory"])' 2>/dev/null || echo target)
else
  target_dir=$CARGO_TARGET_DIR
fi
TROUPE_BIN="$target_dir/release/troupe"
