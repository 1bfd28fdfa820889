#!/usr/bin/env bash
# tract, the ONNX Runtime backend (1 and 2 threads) and Python onnxruntime (1 and 2 threads) on
# the same model and the same input, one after the other: median ms per frame and the ratios.
#
#   ./scripts/bench_backends.sh [MODEL] [RUNS]
#
# BENCH_PROFILE picks the cargo profile (default `bench`; `dev` reuses the test build, whose
# dependencies are optimised the same way, so the runtimes' speed is the same).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}"
model="${1:-models/student-r18-untrained.onnx}"
runs="${2:-10}"
profile="${BENCH_PROFILE:-bench}"
python="${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python"
[ -x "$python" ] && [ -f "$model" ] || ./scripts/setup.sh

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# One input for everyone: the model's input shape, uniform in [0, 1), seed 0.
"$python" - "$model" "$work/input.npy" <<'PY'
import sys
import numpy as np
import onnx
graph_input = onnx.load(sys.argv[1], load_external_data=False).graph.input[0]
shape = [d.dim_value or 1 for d in graph_input.type.tensor_type.shape.dim]
np.save(sys.argv[2], np.random.default_rng(0).random(shape, dtype=np.float32))
PY

cargo bench --locked -p fisheye-depth --profile "$profile" --features ort --bench backends -- \
    "$model" --input "$work/input.npy" --runs "$runs" | tee "$work/rust.txt"
"$python" models/bench_onnxruntime.py "$model" --input "$work/input.npy" --threads 1 2 \
    --runs "$runs" | tee "$work/python.txt"

"$python" - "$work/rust.txt" "$work/python.txt" <<'PY'
import re
import sys
medians = {}
for line in open(sys.argv[1]):
    if m := re.match(r"(tract|ort) threads=(\d+): median ([\d.]+) ms", line):
        medians[f"{m[1]} {m[2]}t"] = float(m[3])
for line in open(sys.argv[2]):
    if m := re.search(r"intra_op_threads=(\d+) median ([\d.]+) ms", line):
        medians[f"python-ort {m[1]}t"] = float(m[2])
print("\nmedian ms/frame   " + "   ".join(f"{k} {v:.1f}" for k, v in medians.items()))
tract = medians["tract 2t"]
for threads in (1, 2):
    rust, python = medians[f"ort {threads}t"], medians[f"python-ort {threads}t"]
    print(f"{threads} thread(s): tract(2t)/ort {tract / rust:.2f}x, ort/python-ort {rust / python:.2f}")
PY
