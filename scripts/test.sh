#!/usr/bin/env bash
# The test command: sets up a fresh machine if needed, then runs every test of the workspace,
# both backends included (tract, and ONNX Runtime from the venv's onnxruntime wheel), and the
# training package's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}"
./scripts/setup.sh
cargo test --workspace --locked --features fisheye-depth/ort "$@"
# The training package's tests (CPU, one thread).
"${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python" -m pytest -q training/tests
