#!/usr/bin/env python3
"""A picture of what the students see: per held-out frame a row of frame | true inverse depth |
each prediction's inverse depth (median-scaled like `eval`), all on the row's one turbo scale
(the 2nd..98th percentile of the true inverse depth), half size. models/README.md shows one.

  python training/scripts/content_sheet.py --out sheet.png --frame DATA/test/s101-normal:30 \
      --prior PRIOR.npy --model old=models/a.onnx --model new=models/b.onnx
"""

import argparse
import pathlib
import sys

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from fisheye_distill.evaluate import (  # noqa: E402
    OnnxStudent, _colour, _frames, scale_prediction)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--frame", action="append", required=True,
                   help="SEQUENCE_ROOT:INDEX (index into mav0/cam0/data.csv)")
    p.add_argument("--prior", type=pathlib.Path, help="per-pixel prior .npy (a column)")
    p.add_argument("--model", action="append", default=[], help="NAME=ONNX (a column each)")
    p.add_argument("--max-depth", type=float, default=20.0)
    a = p.parse_args()
    models = [(n, OnnxStudent(pathlib.Path(f))) for n, f in (m.split("=", 1) for m in a.model)]
    prior = np.load(a.prior).astype(np.float32) if a.prior else None
    rows = []
    for spec in a.frame:
        root, index = spec.rsplit(":", 1)
        root = pathlib.Path(root)
        _, name = _frames(root, 1)[int(index)]
        cam = root / "mav0/cam0"
        stem = pathlib.Path(name).stem
        image = cv2.imread(str(cam / "data" / name), cv2.IMREAD_GRAYSCALE)
        gt = np.load(cam / "depth" / f"{stem}.npy")
        valid = np.isfinite(gt) & (gt > 0) & (gt <= a.max_depth)
        inv_gt = np.where(valid, 1.0 / np.where(valid, gt, 1.0), np.nan)
        lo, hi = np.percentile(inv_gt[valid], [2, 98])
        cells = [cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), _colour(inv_gt, lo, hi, valid)]
        predictions = ([prior] if prior is not None else []) + [m.depth(image) for _, m in models]
        for pred in predictions:
            scaled = scale_prediction(gt, np.where(valid, pred, np.nan), a.max_depth)
            ok = np.isfinite(scaled[0]) if scaled else np.zeros_like(valid)
            inv = np.where(ok, 1.0 / np.where(ok, scaled[0], 1.0), np.nan) if scaled else inv_gt
            cells.append(_colour(inv, lo, hi, ok))
        row = np.concatenate(cells, axis=1)
        rows.append(cv2.resize(row, (row.shape[1] // 2, row.shape[0] // 2),
                               interpolation=cv2.INTER_AREA))
    sheet = np.concatenate(rows, axis=0)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    names = ["frame", "truth"] + (["prior"] if prior is not None else []) + [n for n, _ in models]
    print(f"wrote {a.out}: columns {' | '.join(names)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
