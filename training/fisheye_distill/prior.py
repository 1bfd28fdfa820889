"""The content-free per-pixel depth prior: what a network that ignores the image and only
learns the lens's average room would predict.

  python -m fisheye_distill.prior --data 'data/train/*' --out prior.npy [--every 4] [--float16]
  python -m fisheye_distill.evaluate --prior prior.npy --data 'data/test/*' --pred-out P

Per pixel, the median over the training frames of gt / median(gt of that frame), over the
frame's valid pixels (0 < gt <= max_depth); NaN where a pixel is never valid. Saved as a
float32 (or, with --float16, float16) [H, W] .npy. Build it from training rooms only: scoring it
on held-out rooms measures how much of a score the lens's average room alone explains. Like any
prediction it is median-scaled per frame by the evaluation, so its overall scale is arbitrary.
"""

from __future__ import annotations

import argparse
import glob
import os
import pathlib
import sys
import warnings

import numpy as np

from .evaluate import _frames

# Rows gathered from all frames at once: the per-pixel median needs every frame's value, so the
# frames are read by row blocks (memory-mapped) instead of stacked whole.
ROW_BLOCK = 16


def depth_files(roots: list[pathlib.Path], every: int) -> list[pathlib.Path]:
    files = []
    for root in roots:
        cam = root / "mav0/cam0"
        for _, name in _frames(root, every):
            path = cam / "depth" / f"{pathlib.Path(name).stem}.npy"
            if path.is_file():
                files.append(path)
    return files


def build_prior(files: list[pathlib.Path], max_depth_m: float = 20.0) -> np.ndarray:
    """The per-pixel median of gt / median(valid gt) over `files` (float32 [H, W], NaN where
    never valid). Frames without a valid pixel are left out."""
    maps = [np.load(f, mmap_mode="r") for f in files]
    if not maps:
        raise ValueError("no ground-truth depth map to build a prior from")
    shape = maps[0].shape
    scales, kept = [], []
    for f, m in zip(files, maps):
        if m.shape != shape:
            raise ValueError(f"{f}: shape {m.shape}, the first map is {shape}")
        g = np.asarray(m, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            valid = (g > 0) & (g <= max_depth_m)
        if valid.any():
            scales.append(float(np.median(g[valid])))
            kept.append(m)
    prior = np.full(shape, np.nan, np.float32)
    for r0 in range(0, shape[0], ROW_BLOCK):
        block = np.stack([np.asarray(m[r0:r0 + ROW_BLOCK], dtype=np.float64) for m in kept])
        with np.errstate(invalid="ignore"):
            valid = (block > 0) & (block <= max_depth_m)
        ratios = np.where(valid, block / np.asarray(scales)[:, None, None], np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels stay NaN
            prior[r0:r0 + ROW_BLOCK] = np.nanmedian(ratios, axis=0)
    return prior


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True,
                   help="training dataset roots (glob; repeatable)")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--every", type=int, default=4, help="every Nth frame")
    p.add_argument("--max-depth", type=float, default=20.0)
    p.add_argument("--float16", action="store_true", help="store float16 (half the size)")
    a = p.parse_args(argv)
    roots = sorted({pathlib.Path(x) for pattern in a.data
                    for x in glob.glob(os.path.expanduser(pattern))})
    files = depth_files(roots, max(a.every, 1))
    if not files:
        p.error(f"--data {a.data}: no mav0/cam0/depth/<ts>.npy found")
    prior = build_prior(files, a.max_depth)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    np.save(a.out, prior.astype(np.float16) if a.float16 else prior)
    print(f"{a.out}: {prior.shape[1]}x{prior.shape[0]} prior from {len(files)} frames of "
          f"{len(roots)} sequences, {int(np.isnan(prior).sum())} pixels never valid")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
