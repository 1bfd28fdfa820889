"""Prints the ablation of models/README.md as a Markdown table from ablation.sh's output.

    python training/scripts/ablation_table.py ABL [--baselines constant=0.308,0.476,90.0 ...]

Reads ABL/<variant>/curve.jsonl (the held-out scores at each evaluation) and log.jsonl (the
wall time), one row per variant in the order ablation.sh trains them. Baselines are given as
name=abs_rel,a1,angle from `python -m fisheye_distill.evaluate` on the same frames.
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
    parser.add_argument("--baselines", nargs="*", default=[],
                        help="name=abs_rel,a1,angle_deg rows printed first")
    args = parser.parse_args()
    curves = {name: read_jsonl(args.abl / name / "curve.jsonl") for name, _ in VARIANTS}
    steps = sorted({r["step"] for curve in curves.values() for r in curve})
    conditions = sorted({c for curve in curves.values() for r in curve for c in r["conditions"]})
    head = ["variant"] + [f"abs_rel @{s}" for s in steps] + ["a1", "wall/floor deg"]
    head += conditions + ["s/step"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for baseline in args.baselines:
        name, values = baseline.split("=", 1)
        abs_rel, a1, angle = values.split(",")
        row = [name] + [abs_rel] * len(steps) + [a1, angle] + [""] * len(conditions) + [""]
        print("| " + " | ".join(row) + " |")
    for name, label in VARIANTS:
        curve = curves[name]
        if not curve:
            continue
        by_step = {r["step"]: r for r in curve}
        last = curve[-1]
        log = read_jsonl(args.abl / name / "log.jsonl")
        per_step = f"{log[-1]['wall_s'] / log[-1]['step']:.2f}" if log else ""
        row = [label]
        row += [f"{by_step[s]['abs_rel']:.3f}" if s in by_step else "" for s in steps]
        row += [f"{last['a1']:.3f}", f"{last['wall_floor_angle_error_deg']:.1f}"]
        row += [f"{last['conditions'].get(c, float('nan')):.3f}" for c in conditions]
        row += [per_step]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
