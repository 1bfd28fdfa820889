#!/usr/bin/env python3
"""Where a student's distillation error lies: on training frames of varied rooms, the per-pixel
|norm(student) - norm(teacher bent to it)| of L_sd (losses.scale_invariant_loss with
gamma_matched_teacher), by surface class (`evaluate.class_masks`, the classes `eval` scores)
and by distance from the image centre, beside the same for the ground truth's own inverse depth
(the floor the teacher's blur and noise leave).

  python training/scripts/error_share.py --model models/student-r18-320x192.onnx \
      --data 'DATA-varied3/train/*' --sequences 8 --every 40
"""

import argparse
import glob
import pathlib
import sys

import cv2
import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from fisheye_distill import losses  # noqa: E402
from fisheye_distill.evaluate import OnnxStudent, class_masks  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=pathlib.Path, required=True)
    p.add_argument("--data", required=True, help="glob of ASL folders with depth/ and labels/")
    p.add_argument("--sequences", type=int, default=8)
    p.add_argument("--every", type=int, default=40, help="every Nth frame of each sequence")
    a = p.parse_args()
    torch.set_num_threads(1)
    model = OnnxStudent(a.model)
    roots = sorted(pathlib.Path(r) for r in glob.glob(a.data))[: a.sequences]
    if not roots:
        print(f"no data matches {a.data}", file=sys.stderr)
        return 2
    sums: dict[tuple[str, str], list[float]] = {}
    for root in roots:
        cam = root / "mav0/cam0"
        for path in sorted((cam / "data").glob("*.png"))[:: a.every]:
            image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            labels = cv2.imread(str(cam / "labels" / path.name), cv2.IMREAD_UNCHANGED)
            truth = np.load(cam / "depth" / f"{path.stem}.npy")
            teacher = torch.from_numpy(np.load(cam / "teacher" / f"{path.stem}.npy"))[None, None]
            h, w = image.shape
            yy, xx = np.mgrid[0:h, 0:w]
            radius = np.hypot((xx - w / 2) / (w / 2), (yy - h / 2) / (h / 2))
            masks = {"all": np.ones_like(radius, bool), "centre (r < 0.5)": radius < 0.5,
                     "rim (r > 0.8)": radius > 0.8}
            masks.update(class_masks(labels))
            student = torch.from_numpy((1.0 / model.depth(image)).astype(np.float32))[None, None]
            truth_d = torch.from_numpy((1.0 / truth).astype(np.float32))[None, None]
            both = torch.isfinite(teacher) & torch.isfinite(truth_d)
            teacher = torch.where(both, teacher, torch.tensor(float("nan")))
            for who, d in (("student", student), ("truth", truth_d)):
                bent = losses.gamma_matched_teacher(d, teacher)
                valid = torch.isfinite(bent)
                error = (losses.median_mad_normalise(d, valid)
                         - losses.median_mad_normalise(torch.nan_to_num(bent), valid)).abs()
                error, valid = error[0, 0].numpy(), valid[0, 0].numpy()
                for name, mask in masks.items():
                    m = valid & mask
                    s = sums.setdefault((who, name), [0.0, 0])
                    s[0] += float(error[m].sum())
                    s[1] += int(m.sum())
    total_error, total_pixels = sums[("student", "all")]
    print("| pixels | share of pixels | student L_sd | truth's L_sd | share of the student's error |")
    print("|---|---|---|---|---|")
    for name in ("all", "room", "furniture", "body", "centre (r < 0.5)", "rim (r > 0.8)"):
        s_err, n = sums[("student", name)]
        t_err, tn = sums[("truth", name)]
        print(f"| {name} | {n / total_pixels:.3f} | {s_err / max(n, 1):.3f} | "
              f"{t_err / max(tn, 1):.3f} | {s_err / total_error:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
