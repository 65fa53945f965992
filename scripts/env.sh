# Sourced by the scripts: where the onnxruntime shared library of the pip wheel is.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
  ort_dir=$(python3 -c 'import onnxruntime,os;print(os.path.dirname(onnxruntime.__file__))' 2>/dev/null || true)
  if [ -n "$ort_dir" ]; then
    ORT_DYLIB_PATH=$(ls "$ort_dir"/capi/libonnxruntime.so.* 2>/dev/null | head -n 1)
    export ORT_DYLIB_PATH
  fi
fi
TROUPE_BIN="${CARGO_TARGET_DIR:-target}/release/troupe"
