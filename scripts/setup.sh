#!/usr/bin/env bash
# Installs what the build and the main command need on a fresh Debian machine, and nothing twice:
# system packages, the Python environment of the reference scripts and runtimes, the models.
#   scripts/setup.sh              what `cargo run --release -- run` needs
#   scripts/setup.sh --training   also PyTorch (training and its tests; scripts/test.sh asks for it)
set -euo pipefail
cd "$(dirname "$0")/.."
training=0
for arg in "$@"; do
    case "$arg" in
        --training) training=1 ;;
        *) echo "setup.sh: unknown argument $arg (expected --training)" >&2; exit 2 ;;
    esac
done

cache="${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}"
mkdir -p "$cache"

# System packages the build needs beyond a C compiler: libclang for the V4L2 bindings (bindgen
# in the v4l crate's build script).
apt_packages=(libclang-dev)
need_apt=()
for package in "${apt_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || need_apt+=("$package")
done
if ((${#need_apt[@]})); then
    sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

# Python environment of the reference scripts (goldens, model generation, ONNX Runtime library).
venv="$cache/venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! cat scripts/requirements.txt scripts/requirements-runtime.txt | cmp -s - "$venv/requirements.installed"; then
    "$venv/bin/pip" install -q --disable-pip-version-check -r scripts/requirements.txt
    cat scripts/requirements.txt scripts/requirements-runtime.txt > "$venv/requirements.installed"
fi
# Training (PyTorch, large: see training/requirements.txt), installed once into the same venv,
# only when asked for.
if ((training)) && ! cmp -s training/requirements.txt "$venv/training-requirements.installed"; then
    "$venv/bin/pip" install -q --disable-pip-version-check -r training/requirements.txt
    cp training/requirements.txt "$venv/training-requirements.installed"
fi

# The default depth student (untrained, generated deterministically; see models/README.md).
if [ ! -f models/student-r18-untrained.onnx ]; then
    "$venv/bin/python" models/make_student.py --out models/student-r18-untrained.onnx >/dev/null
fi

# The int8 students the real-time configs run (models/README.md, "int8"): derived, not
# committed, on the committed calibration frames (models/calibration/), once: quantize.py's
# --if-stale skips a file that already records its fp32 model's sha256 and the same recipe, so
# a rerun costs a hash, and a model update re-derives. models/int8.sha256 holds the sha256 each
# file had where it was measured; a CPU whose rounding differs is told, not refused.
while read -r expected file; do
    [ -n "$expected" ] && [ "${expected#\#}" = "$expected" ] || continue
    "$venv/bin/python" models/quantize.py --model "models/${file%.int8.onnx}.onnx" \
        --out "models/$file" --frames models/calibration/* --if-stale --expect-sha256 "$expected"
done < models/int8.sha256
