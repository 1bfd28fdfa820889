"""Counts what `fisheye-depth gateway` sends: messages and bytes per second per key, as a remote
Zenoh peer that only counts (no decoding), for docs/PERFORMANCE.md.

    python scripts/zenoh_rate.py --connect tcp/127.0.0.1:7448 --keys 'fisheye-depth/cam0/*' \
        --keys '0/cam0/**' [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh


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
    started = time.monotonic()

    def on_sample(sample) -> None:
        key = str(sample.key_expr)
        size = len(sample.payload)
        with lock:
            entry = counts.setdefault(key, [0, 0])
            entry[0] += 1
            entry[1] += size

    subscribers = [session.declare_subscriber(key, on_sample) for key in args.keys]
    time.sleep(args.seconds)
    elapsed = time.monotonic() - started
    for subscriber in subscribers:
        subscriber.undeclare()
    session.close()
    with lock:
        report = {
            key: {"messages_per_s": n / elapsed, "megabytes_per_s": b / elapsed / 1e6,
                  "bytes_per_message": b // max(n, 1)}
            for key, (n, b) in sorted(counts.items())
        }
    report["total_megabytes_per_s"] = sum(v["megabytes_per_s"] for v in report.values())
    json.dump(report, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
