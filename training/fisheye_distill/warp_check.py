"""How well each view-synthesis route explains real frames when depth and pose are exact.

  python -m fisheye_distill.warp_check --data 'data/test/*' --width 160 --height 96

For snippets (t, t +- offset) of sequences with ground truth, warps each source with the
ground-truth depth and pose and reports per route the mean photometric error rho on the valid
pixels of the loss grid, the unwarped error for reference, and the share of the fisheye image
the loss covers (for the rectified route: fisheye pixels that some rectified grid point samples
within a pixel's reach). Lower error at equal coverage is the better route.
"""

from __future__ import annotations

import argparse
import glob
import json
import pathlib
import sys

import numpy as np
import torch

from .data import _resize_with_nan, load_sequence, snippets
from .losses import photometric_error
from .warp import ROUTES, ViewSynthesis


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--offset", type=int, default=3)
    p.add_argument("--every", type=int, default=10)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    roots = sorted({pathlib.Path(x) for pattern in a.data for x in glob.glob(pattern)})
    results = {r: {"error": [], "unwarped": [], "valid_share": []} for r in ROUTES}
    coverage = {}
    for root in roots:
        seq = load_sequence(root, a.width, a.height, load_depth=True)
        synths = {r: ViewSynthesis(seq.camera, r) for r in ROUTES}
        for r, synth in synths.items():
            if r == "ray-table":
                coverage[r] = float(synth.target_valid.float().mean())
            else:
                px = (synth.resample_grid[0] + 1) / 2 * torch.tensor([a.width, a.height]) - 0.5
                hit = np.zeros((a.height, a.width), bool)
                inside = synth.target_valid[0, 0]
                u = px[..., 0][inside].round().long().clamp(0, a.width - 1)
                v = px[..., 1][inside].round().long().clamp(0, a.height - 1)
                hit[v.numpy(), u.numpy()] = True
                coverage[r] = float(hit.mean())
        for before, t, after in snippets(seq, a.offset, 0.0)[:: a.every]:
            depth = _resize_with_nan(seq.depth_m[t], a.width, a.height)
            d = torch.from_numpy(np.nan_to_num(depth, nan=1.0))[None, None]
            finite = torch.from_numpy(np.isfinite(depth)).float()[None, None]
            image = lambda i: torch.from_numpy(seq.images[i]).float()[None, None] / 255  # noqa
            for source in (before, after):
                pose = torch.from_numpy(seq.relative_pose(t, source)).float()[None]
                for r, synth in synths.items():
                    warped, valid = synth(image(source), d, pose)
                    valid = valid & (synth.to_loss_grid(finite) > 0.999)
                    target = synth.to_loss_grid(image(t))
                    results[r]["error"].append(
                        float(photometric_error(warped, target)[valid].mean()))
                    results[r]["unwarped"].append(float(
                        photometric_error(synth.to_loss_grid(image(source)), target)[valid].mean()))
                    results[r]["valid_share"].append(float(valid.float().mean()))
    out = {r: {k: float(np.mean(v)) for k, v in m.items()} | {"fisheye_coverage": coverage[r]}
           for r, m in results.items()}
    out["pairs"] = len(results[ROUTES[0]]["error"])
    out["resolution"] = [a.width, a.height]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
