"""Counts what `fisheye-depth gateway` sends: messages and bytes per second per key, as a remote
Zenoh peer that counts without decoding (for docs/PERFORMANCE.md). For the own profile's depth
keys (`.../depth`) it also reads the wire header's sequence and times: depth maps missing
between the first and the last received (sequence gaps), and the latency the gateway adds, from
the moment the daemon had the depth map (capture + capture-to-inference + inference +
postprocess, CLOCK_MONOTONIC) to its arrival here (the same clock: run it on the same host).
For the ros2 profile's depth keys (`<domain>/<camera>/depth/...`) it reads rmw_zenoh's
attachment: the publisher's sequence number (gaps: samples lost between the gateway and here)
and the source time, the frame's capture stamp (CLOCK_REALTIME), so capture -> here.

    python scripts/zenoh_rate.py --connect tcp/127.0.0.1:7448 --keys 'fisheye-depth/cam0/*' \
        --keys '0/cam0/**' [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time

import zenoh

# DepthHeader (docs/wire.md): sequence at 8, capture monotonic at 24, then at 104
# capture_to_inference_start_ns, inference_ns, postprocess_ns.
DEPTH_SEQUENCE = struct.Struct("<Q")
DEPTH_CAPTURE = struct.Struct("<Q")
DEPTH_STAGES = struct.Struct("<QQQ")
# rmw_zenoh's attachment (Jazzy 0.2.4 and later): sequence number and source time, i64 each.
ROS_ATTACHMENT = struct.Struct("<qq")


def percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--keys", action="append", required=True, help="key expressions (repeat)")
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    lock = threading.Lock()
    counts: dict[str, list[int]] = {}
    depth: dict[str, dict] = {}
    started = time.monotonic()

    def on_sample(sample) -> None:
        received_ns = time.monotonic_ns()
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        with lock:
            entry = counts.setdefault(key, [0, 0])
            entry[0] += 1
            entry[1] += len(payload)
            if key.endswith("/depth") and len(payload) >= 128:
                (sequence,) = DEPTH_SEQUENCE.unpack_from(payload, 8)
                (captured,) = DEPTH_CAPTURE.unpack_from(payload, 24)
                to_start, inference, postprocess = DEPTH_STAGES.unpack_from(payload, 104)
                ready = captured + to_start + inference + postprocess
                stats = depth.setdefault(key, {"first": sequence, "last": sequence,
                                               "received": 0, "added_ms": [], "end_to_end_ms": []})
                stats["first"] = min(stats["first"], sequence)
                stats["last"] = max(stats["last"], sequence)
                stats["received"] += 1
                stats["added_ms"].append((received_ns - ready) / 1e6)
                stats["end_to_end_ms"].append((received_ns - captured) / 1e6)
            elif "/depth/" in key and sample.attachment is not None:
                attachment = sample.attachment.to_bytes()
                if len(attachment) >= ROS_ATTACHMENT.size:
                    sequence, stamp = ROS_ATTACHMENT.unpack_from(attachment)
                    stats = depth.setdefault(key, {"first": sequence, "last": sequence,
                                                   "received": 0, "added_ms": [],
                                                   "end_to_end_ms": []})
                    stats["first"] = min(stats["first"], sequence)
                    stats["last"] = max(stats["last"], sequence)
                    stats["received"] += 1
                    stats["end_to_end_ms"].append((time.time_ns() - stamp) / 1e6)

    subscribers = [session.declare_subscriber(key, on_sample) for key in args.keys]
    time.sleep(args.seconds)
    elapsed = time.monotonic() - started
    for subscriber in subscribers:
        subscriber.undeclare()
    session.close()
    with lock:
        report: dict = {
            key: {"messages_per_s": n / elapsed, "megabytes_per_s": b / elapsed / 1e6,
                  "bytes_per_message": b // max(n, 1)}
            for key, (n, b) in sorted(counts.items())
        }
        report["total_megabytes_per_s"] = sum(v["megabytes_per_s"] for v in report.values())
        for key, stats in depth.items():
            span = stats["last"] - stats["first"] + 1
            report[key]["depth"] = {
                "received": stats["received"], "sequence_span": span,
                "missing": span - stats["received"],
                "added_latency_ms": {"p50": percentile(stats["added_ms"], 50),
                                     "p99": percentile(stats["added_ms"], 99),
                                     "max": max(stats["added_ms"], default=None)},
                "capture_to_remote_ms": {"p50": percentile(stats["end_to_end_ms"], 50),
                                         "p99": percentile(stats["end_to_end_ms"], 99)},
            }
    json.dump(report, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
