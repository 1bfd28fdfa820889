#!/usr/bin/env bash
# Every runtime side by side in one run, on the same synthetic frames: each backend the binary
# has (auto, tract, ort, openvino) x precision (fp32, int8) x input size (640x384, 320x192),
# each as the service (`bench --reference`: the real pipeline in lock-step, then the same
# runner bare on the same preprocessed input), plus Python onnxruntime fp32 as an outside
# reference, the two-camera config, and the machine's physical limit. One table at the end;
# every run's JSON stays in the output folder. Combinations the binary refuses (a backend not
# built in, a precision or size it does not know, a missing model) are listed as skipped.
#
#   ./scripts/bench_all.sh [--frames N] [--warmup N] [--threads N] [--out DIR]
#
# Environment:
#   BIN        a built fisheye-depth (default: `cargo build --release` with every feature of
#              Cargo.toml among ort and openvino, binary from $CARGO_TARGET_DIR)
#   MODEL_640  a 640x384 student (default models/student-r18-untrained.onnx, which setup.sh
#              generates: the same network and cost as a trained one)
#   MODEL_320  the 320x192 student (default models/student-r18-320x192.onnx, the shipped one)
#   MODEL_<W>x<H>_INT8  a separate int8 model for that size, where precision = "int8" does not
#              derive it from the fp32 path itself
#   BACKENDS, PRECISIONS, SIZES  space-separated subsets (defaults: all of the above)
#
# Take the figures you report on a quiet machine (nothing else running: see docs/PERFORMANCE.md).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}"

frames=30
warmup=3
threads=2
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --frames) frames="$2"; shift 2 ;;
        --warmup) warmup="$2"; shift 2 ;;
        --threads) threads="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
out="${out:-$(mktemp -d /tmp/bench-all.XXXXXX)}"
mkdir -p "$out"
python="${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python"
[ -x "$python" ] || python=python3

if [ -z "${BIN:-}" ]; then
    features=()
    for feature in ort openvino; do
        if grep -Eq "^$feature *= *\[" Cargo.toml; then features+=("$feature"); fi
    done
    feature_list="$(IFS=,; echo "${features[*]}")"
    nice -n 10 cargo build --locked --release ${feature_list:+--features "$feature_list"} \
        --bin fisheye-depth >&2
    BIN="$CARGO_TARGET_DIR/release/fisheye-depth"
fi
model_640="$(realpath -m "${MODEL_640:-models/student-r18-untrained.onnx}")"
model_320="$(realpath -m "${MODEL_320:-models/student-r18-320x192.onnx}")"
backends="${BACKENDS:-auto tract ort openvino}"
precisions="${PRECISIONS:-fp32 int8}"
sizes="${SIZES:-640x384 320x192}"

: >"$out/skipped.txt"
for size in $sizes; do
    width="${size%x*}"
    height="${size#*x}"
    case "$size" in
        640x384) model="$model_640" ;;
        320x192) model="$model_320" ;;
        *) echo "size $size: no model" >>"$out/skipped.txt"; continue ;;
    esac
    for precision in $precisions; do
        precision_model="$model"
        override="MODEL_${size}_$(echo "$precision" | tr '[:lower:]' '[:upper:]')"
        [ -n "${!override:-}" ] && precision_model="$(realpath -m "${!override}")"
        if [ ! -f "$precision_model" ]; then
            echo "$size $precision: no model at $precision_model" >>"$out/skipped.txt"
            continue
        fi
        for backend in $backends; do
            name="$backend-$precision-$size"
            config="$out/$name.toml"
            {
                echo "[model]"
                echo "path = \"$precision_model\""
                echo "backend = \"$backend\""
                echo "input-width = $width"
                echo "input-height = $height"
                echo "threads = $threads"
                # fp32 is every binary's default: only int8 needs the key.
                [ "$precision" = fp32 ] || echo "precision = \"$precision\""
            } >"$config"
            echo "== $name" >&2
            if ! "$BIN" bench --config "$config" --frames "$frames" --warmup "$warmup" \
                --reference --json "$out/$name.json" >"$out/$name.txt" 2>"$out/$name.err"; then
                reason="$(grep -Ev '^\s*$' "$out/$name.err" | tail -n 3 | tr '\n' ' ')"
                echo "$name: ${reason:-failed}" >>"$out/skipped.txt"
                rm -f "$out/$name.json"
            fi
        done
        # Python onnxruntime on the same model: an outside check of the bare fp32 figure.
        if [ "$precision" = fp32 ] && "$python" -c "import onnxruntime" 2>/dev/null; then
            "$python" models/bench_onnxruntime.py "$precision_model" --threads "$threads" \
                --runs "$frames" --warmup "$warmup" >"$out/python-ort-fp32-$size.txt" 2>&1 ||
                echo "python-ort-fp32-$size: failed" >>"$out/skipped.txt"
        fi
    done
done

# Two cameras on the same cores, the default backend.
echo "== glasses (2 cameras)" >&2
"$BIN" bench --config configs/glasses.toml --frames "$frames" --warmup "$warmup" --reference \
    --json "$out/glasses.json" >"$out/glasses.txt" 2>"$out/glasses.err" ||
    echo "glasses: $(tail -n 1 "$out/glasses.err")" >>"$out/skipped.txt"

"$python" - "$out" <<'PY'
import glob
import json
import os
import re
import sys

out = sys.argv[1]
# 16.0 GMAC (32.0 GFLOP) at 640x384; the student's cost scales with the pixel count.
def gflop(width, height):
    return 32.0 * width * height / (640 * 384)

rows = []
for path in sorted(glob.glob(os.path.join(out, "*-*-*x*.json"))):
    name = os.path.basename(path)[: -len(".json")]
    requested, precision, size = name.split("-")
    r = json.load(open(path))
    ref = r.get("reference") or {}
    rows.append({
        "name": name, "requested": requested, "backend": r["backend"], "precision": precision,
        "size": size, "width": r["network_width"], "height": r["network_height"],
        "frame_ms": 1e3 / r["fps"], "e2e": r["stages"]["end_to_end"]["p50_ms"],
        "inference": r["stages"]["inference"]["p50_ms"], "bare": ref.get("p50_ms"),
        "ratio": (ref.get("service_over_bare") or {}).get("end_to_end"),
        "outside": r["outside_model"]["share_of_end_to_end"],
        "skipped": r["frames_skipped"],
    })
python_bare = {}
for path in glob.glob(os.path.join(out, "python-ort-fp32-*.txt")):
    size = path.rsplit("-", 1)[1][: -len(".txt")]
    for line in open(path):
        if m := re.search(r"median ([\d.]+) ms", line):
            python_bare[size] = float(m[1])

print(f"\n{'runtime':<16} {'prec':<5} {'input':<8} {'service ms':>10} {'e2e p50':>9} "
      f"{'infer p50':>9} {'bare p50':>9} {'svc/bare':>8} {'outside':>8} {'GFLOP/s':>8} "
      f"{'/ort-bare':>9}")
def fmt(value, spec):
    return format(value, spec) if value is not None else "-"
for row in rows:
    ort = next((o for o in rows if o["backend"] == "ort" and o["requested"] == "ort"
                and o["precision"] == "fp32" and o["size"] == row["size"]), None)
    against = row["frame_ms"] / ort["bare"] if ort and ort["bare"] else None
    label = row["backend"] if row["requested"] != "auto" else f"auto->{row['backend']}"
    rate = gflop(row["width"], row["height"]) / (row["bare"] / 1e3) if row["bare"] else None
    print(f"{label:<16} {row['precision']:<5} {row['size']:<8} {row['frame_ms']:>10.1f} "
          f"{row['e2e']:>9.1f} {row['inference']:>9.1f} {fmt(row['bare'], '>9.1f')} "
          f"{fmt(row['ratio'], '>8.3f')} {100 * row['outside']:>7.2f}% {fmt(rate, '>8.1f')} "
          f"{fmt(against, '>9.3f')}")
for size, ms in sorted(python_bare.items()):
    w, h = (int(v) for v in size.split("x"))
    print(f"{'python-ort bare':<16} {'fp32':<5} {size:<8} {'-':>10} {'-':>9} {'-':>9} "
          f"{ms:>9.1f} {'-':>8} {'-':>8} {gflop(w, h) / (ms / 1e3):>8.1f}")

# The machine's physical limit: cores x clock x fp32 FLOP per cycle of its widest FMA.
flags = open("/proc/cpuinfo").read()
cores = os.cpu_count() or 1
mhz = None
for line in os.popen("lscpu 2>/dev/null"):
    if m := re.match(r"CPU max MHz:\s+([\d.]+)", line):
        mhz = float(m[1])
if mhz is None:
    m = re.search(r"cpu MHz\s*:\s*([\d.]+)", flags)
    mhz = float(m[1]) if m else 2000.0
# Two FMA units per core (Skylake-SP and later server cores): lanes x 2 FLOP x 2 units.
lanes = 16 if " avx512f" in flags else 8 if " fma" in flags else 4
flop_per_cycle = lanes * 2 * (2 if lanes > 4 else 1)
peak = cores * mhz / 1e3 * flop_per_cycle
print(f"\nmachine peak fp32: {cores} cores x {mhz / 1e3:.2f} GHz x {flop_per_cycle} FLOP/cycle "
      f"= {peak:.0f} GFLOP/s -> {gflop(640, 384) / peak * 1e3:.0f} ms per 640x384 frame, "
      f"{gflop(320, 192) / peak * 1e3:.0f} ms per 320x192 frame")

glasses = os.path.join(out, "glasses.json")
if os.path.exists(glasses):
    r = json.load(open(glasses))
    cams = ", ".join(f"{c['camera']} {c['fps']:.2f} fps" for c in r["per_camera"])
    ref = r.get("reference") or {}
    print(f"2 cameras ({r['backend']}, {r['threads_per_worker']} thread(s) per worker): {cams}; "
          f"inference p50 {r['stages']['inference']['p50_ms']:.1f} ms, "
          f"bare p50 {fmt(ref.get('p50_ms'), '.1f')} ms")
skipped = open(os.path.join(out, "skipped.txt")).read().strip()
if skipped:
    print("\nskipped:\n" + skipped)
print(f"\nJSON and logs: {out}")
PY
