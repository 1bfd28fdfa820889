"""Where the metric scale from the stereo partner is off, per sequence of an `eval_stereo.sh`
run (docs/stereo.md): the median over frames of each frame's median truth / prediction over all
valid pixels, per true-depth band, and split by texture. Textured pixels are those the sweep can
use (an intensity gradient of at least 10 grey levels per pixel, `[stereo] min-gradient`'s
default); the share of the lens at >= 250 grey levels says how much of the view is blown out.

    python training/scripts/stereo_bias.py OUT [--every 3]

OUT is eval_stereo.sh's output folder (OUT/pred/<sequence>/depth/*.npy, OUT/data/<sequence>).
"""

from __future__ import annotations

import argparse
import pathlib

import cv2
import numpy as np

BANDS_M = [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, 100.0)]
MIN_GRADIENT = 10.0
SATURATED = 250


def gradient(image: np.ndarray) -> np.ndarray:
    """Half the central-difference gradient's length, as the sweep computes it."""
    gx = np.zeros_like(image)
    gy = np.zeros_like(image)
    gx[:, 1:-1] = image[:, 2:] - image[:, :-2]
    gy[1:-1] = image[2:] - image[:-2]
    return 0.5 * np.hypot(gx, gy)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=pathlib.Path)
    parser.add_argument("--every", type=int, default=3, help="every n-th frame")
    args = parser.parse_args()
    print("sequence | all | " + " | ".join(f"{lo:g}-{hi:g} m" for lo, hi in BANDS_M)
          + " | textured | untextured | blown out")
    for pred in sorted((args.out / "pred").iterdir()):
        cam = args.out / "data" / pred.name / "mav0" / "cam0"
        rows: dict[str, list[float]] = {}
        for path in sorted((pred / "depth").glob("*.npy"))[::args.every]:
            p = np.load(path)
            t = np.load(cam / "depth" / path.name)
            image = cv2.imread(str(cam / "data" / f"{path.stem}.png"), cv2.IMREAD_GRAYSCALE)
            image = image.astype(np.float32)
            ok = np.isfinite(p) & np.isfinite(t) & (p > 0) & (t > 0.05)
            ratio = t / np.where(ok, p, 1.0)
            textured = gradient(image) >= MIN_GRADIENT
            masks = {"all": ok, "textured": ok & textured, "untextured": ok & ~textured}
            for lo, hi in BANDS_M:
                masks[f"{lo:g}-{hi:g}"] = ok & (t >= lo) & (t < hi)
            for name, mask in masks.items():
                if mask.sum() >= 50:
                    rows.setdefault(name, []).append(float(np.median(ratio[mask])))
            rows.setdefault("blown", []).append(float(np.mean(image[ok] >= SATURATED)))

        def cell(name: str) -> str:
            values = rows.get(name)
            return f"{np.median(values):.3f}" if values else "-"

        bands = " | ".join(cell(f"{lo:g}-{hi:g}") for lo, hi in BANDS_M)
        print(f"{pred.name} | {cell('all')} | {bands} | {cell('textured')} | "
              f"{cell('untextured')} | {100 * np.mean(rows['blown']):.0f} %")


if __name__ == "__main__":
    main()
