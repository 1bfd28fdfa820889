#!/usr/bin/env bash
# What the bridge and the gateway send and what they cost, on the synthetic camera at 30 Hz
# (docs/PERFORMANCE.md, "Off the glasses"). Runs on a quiet machine, one phase after another:
#   1. the daemon alone (its depth rate, the reference);
#   2. the daemon, the bridge (defaults) and a viewer that counts without decoding;
#   3. the same with `bridge --cpu-priority normal` (the default is SCHED_IDLE: the bridge runs
#      only on cores the daemon leaves idle);
#   4. the same with `bridge --raw --rate frame=0 --rate depth=0 --rate cloud=0 --cloud-every 1`
#      (everything raw, every message: what the bridge sent before);
#   5. the daemon, the gateway (defaults: the ros2 profile) and a Zenoh peer counting every key
#      for GATEWAY_S seconds: bytes per second per key, the gateway's CPU, depth maps missing
#      (rmw_zenoh's sequence numbers) and capture -> peer;
#   6. the same with `gateway --profile own,ros2` (the exact wire format added), the peer on
#      every key: missing depth maps and the latency the gateway adds (the wire header's times);
#   7. `gateway --profile own` with the peer on the depth key alone, PHASE_S seconds.
# Each phase prints JSON lines; the daemon's rate is the mean of its `stats` lines' fps_out after
# the first 10 s, the helpers' CPU from /proc/<pid>/stat over the measured window.
# CONFIG=configs/synthetic-realtime.toml runs the daemon with that config (default: its own
# default config); PHASES="alone gateway ..." runs those phases alone (alone, bridge, gateway,
# gateway-both, gateway-depth; default: all).
#   [CONFIG=C] [PHASES=...] scripts/link_measure.sh [PHASE_S=60] [GATEWAY_S=300] > link.jsonl
set -euo pipefail
cd "$(dirname "$0")/.."
phase_s=${1:-60}
gateway_s=${2:-300}
phases=" ${PHASES:-alone bridge gateway gateway-both gateway-depth} "
bin=${FISHEYE_DEPTH_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/fisheye-depth/target}/release/fisheye-depth}
python=${FISHEYE_DEPTH_CACHE:-$HOME/.cache/fisheye-depth}/venv/bin/python
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
ticks=$(getconf CLK_TCK)

cpu_s() {  # utime + stime of a process, in seconds
    awk -v t="$ticks" '{print ($14 + $15) / t}' "/proc/$1/stat"
}

daemon_rate() {  # mean fps_out of the daemon's stats lines after the first 10 s
    "$python" - "$1" <<'EOF'
import re, sys
rates = [float(m.group(1)) for m in re.finditer(r'fps_out="?([0-9.]+)', open(sys.argv[1]).read())]
rates = rates[2:] or rates
print(f"{sum(rates) / len(rates):.2f}" if rates else "nan")
EOF
}

start_daemon() {  # $1: log file; the synthetic camera at 30 Hz
    RUST_LOG=info "$bin" run ${CONFIG:+--config "$CONFIG"} --prefix "fd-link-$$" >/dev/null 2>"$1" &
    daemon=$!
    sleep 5
}

stop() { kill -TERM "$@" 2>/dev/null || true; wait "$@" 2>/dev/null || true; }

wanted() { [[ "$phases" == *" $1 "* ]]; }

# 1. The daemon alone.
if wanted alone; then
    start_daemon "$work/alone.log"
    sleep "$phase_s"
    stop "$daemon"
    echo "{\"phase\": \"daemon alone\", \"depth_per_s\": $(daemon_rate "$work/alone.log")}"
fi

# 2, 3 and 4. The bridge with a viewer.
wanted bridge && for mode in default normal raw; do
    extra=()
    [ "$mode" = raw ] && extra=(--raw --rate frame=0 --rate depth=0 --rate cloud=0 --cloud-every 1)
    [ "$mode" = normal ] && extra=(--cpu-priority normal)
    start_daemon "$work/bridge-$mode.log"
    "$bin" bridge --port 0 --prefix "fd-link-$$" "${extra[@]}" >"$work/bridge.out" 2>/dev/null &
    bridge=$!
    sleep 2
    url=$(head -1 "$work/bridge.out" | awk '{print $NF}')
    before=$(cpu_s "$bridge")
    "$python" scripts/foxglove_check.py "$url" --count-only --seconds "$phase_s" >"$work/viewer.json"
    after=$(cpu_s "$bridge")
    stop "$bridge" "$daemon"
    "$python" - "$work/viewer.json" "$mode" "$(daemon_rate "$work/bridge-$mode.log")" \
        "$(echo "($after - $before) / $phase_s * 100" | bc -l)" <<'EOF'
import json, sys
viewer = json.load(open(sys.argv[1]))
print(json.dumps({"phase": f"bridge {sys.argv[2]}", "depth_per_s": float(sys.argv[3]),
                  "bridge_cpu_pct": round(float(sys.argv[4]), 1), "viewer": viewer}))
EOF
done

# 5, 6 and 7. The gateway with a Zenoh peer on loopback: $1 the phase's name, $2 its seconds,
# $3 the gateway's profiles, then the peer's key expressions.
gateway_phase() {
    local name=$1 seconds=$2 profiles=$3
    shift 3
    local keys=()
    for key in "$@"; do keys+=(--keys "$key"); done
    port=$((20000 + ($$ + ${#name}) % 20000))
    start_daemon "$work/$name.log"
    RUST_LOG=info "$bin" gateway --prefix "fd-link-$$" --zenoh-prefix "fd-link-$$" \
        --profile "$profiles" --listen "tcp/127.0.0.1:$port" 2>"$work/$name.err" &
    gateway=$!
    sleep 2
    before=$(cpu_s "$gateway")
    "$python" scripts/zenoh_rate.py --connect "tcp/127.0.0.1:$port" "${keys[@]}" \
        --seconds "$seconds" >"$work/zenoh.json"
    after=$(cpu_s "$gateway")
    stop "$gateway" "$daemon"
    "$python" - "$work/zenoh.json" "$(daemon_rate "$work/$name.log")" \
        "$(echo "($after - $before) / $seconds * 100" | bc -l)" "$work/$name.err" "$name" \
        "$profiles" <<'EOF'
import json, re, sys
peer = json.load(open(sys.argv[1]))
lost = [int(m.group(1)) for m in re.finditer(r'lost=(\d+)', open(sys.argv[4]).read())]
print(json.dumps({"phase": sys.argv[5], "profiles": sys.argv[6],
                  "depth_per_s": float(sys.argv[2]),
                  "gateway_cpu_pct": round(float(sys.argv[3]), 1),
                  "gateway_subscribers_lost": sum(lost), "peer": peer}))
EOF
}

if wanted gateway; then
    gateway_phase gateway "$gateway_s" ros2 "fd-link-$$/cam0/*" '0/cam0/**'
fi
if wanted gateway-both; then
    gateway_phase gateway-both "$gateway_s" own,ros2 "fd-link-$$/cam0/*" '0/cam0/**'
fi
if wanted gateway-depth; then
    gateway_phase gateway-depth "$phase_s" own "fd-link-$$/cam0/depth"
fi
