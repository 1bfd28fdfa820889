#!/usr/bin/env python3
"""Markdown table of evaluation JSON files (fisheye_distill.evaluate or `fisheye-depth eval`).

  python training/scripts/metrics_table.py NAME=FILE.json ...
"""

import json
import sys

KEYS = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]


def main() -> int:
    header = "| variant | " + " | ".join(KEYS) + " | flatness | wall/floor angle err (deg) | images |"
    print(header)
    print("|" + "---|" * (len(KEYS) + 4))
    for arg in sys.argv[1:]:
        name, path = arg.split("=", 1)
        r = json.load(open(path))
        cells = [f"{r[k]:.3f}" for k in KEYS]
        print(f"| {name} | " + " | ".join(cells)
              + f" | {r.get('flatness_rel', r.get('flatness')):.4f} | {r['wall_floor_angle_error_deg']:.1f} | {r['images']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
