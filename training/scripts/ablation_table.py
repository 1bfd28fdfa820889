"""Prints the ablation of models/README.md as a Markdown table from ablation.sh's output.

    python training/scripts/ablation_table.py ABL [--baseline NAME=EVAL.json ...]

Reads ABL/<variant>/curve.jsonl (the held-out scores at each evaluation), one row per variant in the order ablation.sh trains them. A baseline is the JSON
that `python -m fisheye_distill.evaluate --constant|--teacher pseudo-depth --every 15` prints
for the same held-out frames (the curve's frames).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

VARIANTS = [
    ("no-distill", "photometric only (dataset poses)"),
    ("sid-ord-const", "+ SID + ORD, constant weight"),
    ("sid-decay", "+ SID, decayed"),
    ("sid-ord-decay", "+ SID + ORD, decayed (the paper's)"),
    ("sid-ord-decay-posenet", "+ SID + ORD, decayed, PoseNet poses"),
]


def read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("abl", type=Path)
    parser.add_argument("--baseline", action="append", default=[],
                        help="NAME=EVAL.json, a row printed first")
    args = parser.parse_args()
    curves = {name: read_jsonl(args.abl / name / "curve.jsonl") for name, _ in VARIANTS}
    steps = sorted({r["step"] for curve in curves.values() for r in curve})
    # The last evaluation falls a step or two before the final one: keep the final.
    steps = [s for s in steps if not any(s < t <= s + 5 for t in steps)]
    conditions = sorted({c for curve in curves.values() for r in curve for c in r["conditions"]})
    head = ["variant"] + [f"abs_rel @{s}" for s in steps] + ["a1", "wall/floor deg"]
    head += conditions
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for baseline in args.baseline:
        name, path = baseline.split("=", 1)
        result = json.loads(Path(path).read_text())
        overall = result.get("overall", result)
        row = [name] + [""] * (len(steps) - 1) + [f"{overall['abs_rel']:.3f}"]
        row += [f"{overall['a1']:.3f}", f"{overall['wall_floor_angle_error_deg']:.1f}"]
        row += [f"{result['conditions'][c]['abs_rel']:.3f}" for c in conditions]
        print("| " + " | ".join(row) + " |")
    for name, label in VARIANTS:
        curve = curves[name]
        if not curve:
            continue
        by_step = {r["step"]: r for r in curve}
        last = curve[-1]
        row = [label]
        row += [f"{by_step[s]['abs_rel']:.3f}" if s in by_step else "" for s in steps]
        row += [f"{last['a1']:.3f}", f"{last['wall_floor_angle_error_deg']:.1f}"]
        row += [f"{last['conditions'].get(c, float('nan')):.3f}" for c in conditions]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
