#!/usr/bin/env bash
# Soak test: the daemon at max rate on a looped replay with 4 subscribers, for a given time.
# Samples the daemon's RSS and the shared-memory segments every 30 s and checks, at the end, that
# RSS stayed flat, the segments stayed the same, and subscribers that kept up lost no sequence
# number.
#
#   scripts/soak.sh [--minutes 30] [--model PATH] [--out DIR]
#
# Uses the binary of `cargo build` (dev profile, dependencies optimised) unless FISHEYE_DEPTH_BIN
# names another. Writes DIR/samples.csv, DIR/summary.txt and the subscribers' logs.
set -euo pipefail
cd "$(dirname "$0")/.."

minutes=30
model=tests/fixtures/models/tiny-student.onnx
out=""
while (($#)); do
    case "$1" in
        --minutes) minutes="$2"; shift 2 ;;
        --model) model="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        *) echo "usage: $0 [--minutes N] [--model PATH] [--out DIR]" >&2; exit 2 ;;
    esac
done
out="${out:-$(mktemp -d /tmp/fisheye-depth-soak.XXXXXX)}"
mkdir -p "$out"

if [ -z "${FISHEYE_DEPTH_BIN:-}" ]; then
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}"
    cargo build --locked --quiet
    FISHEYE_DEPTH_BIN="$CARGO_TARGET_DIR/debug/fisheye-depth"
fi
bin="$FISHEYE_DEPTH_BIN"
prefix="fisheye-depth-soak-$$"

echo "soak: ${minutes} min, model $model, prefix $prefix, results in $out"
RUST_LOG=warn "$bin" synth --out "$out/replay" --frames 60 --seed 7 >/dev/null

# The daemon's shared-memory segments: the /dev/shm files it has mapped (other iceoryx2 users on
# the machine do not count).
daemon_segments() { awk '$6 ~ /^\/dev\/shm\/iox2_/ {print $6}' "/proc/$1/maps" | sort -u; }
rss_kib() { awk '/^VmRSS:/ {print $2}' "/proc/$1/status"; }

RUST_LOG=info "$bin" run --prefix "$prefix" --source "$out/replay" --loop --max-rate \
    --model "$model" 2>"$out/daemon.log" &
daemon=$!
subscribers=()
for stream in depth depth cloud frame; do
    i=${#subscribers[@]}
    "$bin" echo cam0 "$stream" --prefix "$prefix" --idle-timeout-s 20 >"$out/subscriber-$i-$stream.log" 2>&1 &
    subscribers+=($!)
done

echo "elapsed_s,rss_kib,shm_segments,shm_bytes" >"$out/samples.csv"
start=$(date +%s)
end=$((start + minutes * 60))
sleep 10
while [ "$(date +%s)" -lt "$end" ]; do
    if ! kill -0 "$daemon" 2>/dev/null; then
        echo "soak: the daemon died" >&2
        break
    fi
    daemon_segments "$daemon" >"$out/segments.txt"
    segments=$(wc -l <"$out/segments.txt")
    bytes=$(xargs -r stat -c %s <"$out/segments.txt" | awk '{s+=$1} END {print s+0}')
    echo "$(($(date +%s) - start)),$(rss_kib "$daemon"),$segments,$bytes" >>"$out/samples.csv"
    sleep 30
done
kill -TERM "$daemon" 2>/dev/null || true
daemon_status=0
wait "$daemon" || daemon_status=$?
for pid in "${subscribers[@]}"; do wait "$pid" || true; done
left=0
while read -r segment; do [ -e "$segment" ] && left=$((left + 1)); done <"$out/segments.txt"

"${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python" - "$out" "$daemon_status" "$left" <<'EOF' | tee "$out/summary.txt"
import csv, pathlib, re, sys

out, daemon_status, left = pathlib.Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rows = list(csv.DictReader(open(out / "samples.csv")))
ok = daemon_status == 0 and len(rows) >= 2
if rows:
    first, last = rows[0], rows[-1]
    rss = [int(r["rss_kib"]) for r in rows]
    segments = {int(r["shm_segments"]) for r in rows}
    # RSS moves by several MiB between samples (allocator arenas, page cache of the replay); a
    # leak shows as a higher peak in the second half than in the first.
    half = max(len(rss) // 2, 1)
    first_peak, last_peak = max(rss[:half]), max(rss[half:] or rss)
    growth = (last_peak - first_peak) / max(first_peak, 1)
    print(f"duration {last['elapsed_s']} s, {len(rows)} samples")
    print(f"daemon RSS: start {rss[0] / 1024:.1f} MiB, end {rss[-1] / 1024:.1f} MiB; peak of the first half "
          f"{first_peak / 1024:.1f} MiB, of the second half {last_peak / 1024:.1f} MiB ({growth * 100:+.2f} %)")
    print(f"shared-memory segments while running: {sorted(segments)}; bytes {first['shm_bytes']} -> {last['shm_bytes']}")
    ok = ok and abs(growth) < 0.05 and len(segments) == 1
print(f"daemon exit status {daemon_status}; segments left after exit: {left}")
ok = ok and left == 0
for log in sorted(out.glob("subscriber-*.log")):
    sequences = [int(m.group(1)) for m in re.finditer(r"^\w+ seq (\d+) ", log.read_text(), re.M)]
    gaps = sum(b - a - 1 for a, b in zip(sequences, sequences[1:]) if b > a + 1)
    disorder = sum(1 for a, b in zip(sequences, sequences[1:]) if b <= a)
    print(f"{log.name}: {len(sequences)} messages, {gaps} sequence numbers missed, {disorder} out of order")
    ok = ok and disorder == 0 and len(sequences) > 0 and ("frame" in log.name or gaps == 0)
print("SOAK PASSED" if ok else "SOAK FAILED")
sys.exit(0 if ok else 1)
EOF
