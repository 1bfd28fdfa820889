#!/usr/bin/env bash
# The test command: sets up a fresh machine if needed, then runs every test of the workspace,
# every backend included (tract; ONNX Runtime and OpenVINO from the venv's wheels, default
# features), and the training package's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}"
./scripts/setup.sh --training
cargo test --workspace --locked "$@"
# The training package's tests (CPU, one thread).
"${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python" -m pytest -q training/tests
