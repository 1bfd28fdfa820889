#!/usr/bin/env python3
"""The committed int8 calibration frames (models/calibration/), so the set-up can quantize
without the service's binary:

    python models/make_calibration.py --synth target/release/fisheye-depth

renders quantize.py's own `--synth` set (4 frames of each condition, seeds 1000-1003) and stores
each frame resized the way the service and quantize.py resize it (OpenCV bilinear, half-pixel
centres) to the real-time students' input, 320x192, with the `dataset.toml` synth wrote (it names
the condition). Quantizing a 320x192 student on these frames gives the same bytes as
`quantize.py --synth`.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quantize import CONDITIONS, frame_files, synthesize  # noqa: E402

OUT = Path(__file__).resolve().parent / "calibration"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--synth", metavar="BINARY", required=True)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=192)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="fisheye-depth-calibration-") as tmp:
        folders = synthesize(args.synth, Path(tmp), 4, 1000)
        if args.out.exists():
            shutil.rmtree(args.out)
        for condition, folder in zip(CONDITIONS, folders):
            target = args.out / condition
            target.mkdir(parents=True)
            shutil.copy(folder / "dataset.toml", target / "dataset.toml")
            for index, frame in enumerate(frame_files(folder)):
                gray = cv2.imread(str(frame), cv2.IMREAD_GRAYSCALE)
                small = cv2.resize(gray, (args.width, args.height), interpolation=cv2.INTER_LINEAR)
                cv2.imwrite(str(target / f"{index:03d}.png"), small,
                            [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
