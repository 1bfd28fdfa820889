#!/usr/bin/env python3
"""Can the student fit a handful of training frames? Trains a student on N fixed snippets of one
sequence (two batches, alternating) and prints the scale-invariant and gradient-matching terms
on them every 25 steps; the predictions go to OUT/pred-<step>.npy (disparity, [N,1,H,W]) beside
OUT/image.npy and OUT/teacher.npy, to look at. `--loss full` is train.py's objective (photometric,
smoothness, L_sd and gradient matching, teacher weight 2); `--loss distill` leaves only the last
two. A network that cannot fit eight frames has a capacity or loss problem; one that can but does
not fit the whole set is short of steps.

  python training/scripts/overfit_check.py --init models/student-r18-320x192.onnx \
      --sequence DATA-varied3/train/s28-normal --out OUT --loss full --steps 200 --lr 1e-4
"""

import argparse
import json
import pathlib
import random
import sys
import time

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from fisheye_distill import losses  # noqa: E402
from fisheye_distill.data import load_sequence, snippets  # noqa: E402
from fisheye_distill.networks import DISP_A, DISP_B  # noqa: E402
from fisheye_distill.train import Settings, Trainer, make_batch  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--init", type=pathlib.Path, required=True)
    p.add_argument("--sequence", type=pathlib.Path, required=True)
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--loss", choices=("full", "distill"), default="full")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--frames", type=int, default=8, help="fixed snippets (even)")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    seq = load_sequence(a.sequence, 320, 192, max_frames=120)
    items = [(seq, t) for t in snippets(seq, 6, 0.004)]
    random.Random(0).shuffle(items)
    half = a.frames // 2
    if len(items) < 2 * half or half < 1:
        print(f"{a.sequence}: {len(items)} snippets, {a.frames} asked", file=sys.stderr)
        return 2
    settings = Settings(width_px=320, height_px=192, frame_offset=6, ordinal=False, decay=False,
                        distill_weight=2.0, freeze_bn=True, lr=a.lr, gradient_weight=1.0,
                        loss_scales=(0,), batch=half)
    trainer = Trainer(settings, seq.camera, init=a.init)
    batches = [make_batch(items[:half], True), make_batch(items[half:2 * half], True)]
    a.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    for step in range(a.steps + 1):
        if step % 25 == 0 or step == a.steps:
            trainer.depth.eval()
            sd = gm = 0.0
            predictions = []
            with torch.no_grad():
                for b in batches:
                    d = DISP_A * trainer.depth(b.target)[0] + DISP_B
                    sd += float(losses.scale_invariant_loss(d, b.teacher)) / len(batches)
                    gm += float(losses.gradient_matching_loss(d, b.teacher)) / len(batches)
                    predictions.append(d.numpy())
            print(json.dumps({"loss": a.loss, "step": step, "sd": round(sd, 4),
                              "gm": round(gm, 4), "wall_s": round(time.time() - started)}),
                  flush=True)
            np.save(a.out / f"pred-{step:04d}.npy", np.concatenate(predictions))
        if step == a.steps:
            break
        trainer.train_mode()
        parts = trainer.losses(batches[step % 2])
        total = parts["total"] if a.loss == "full" else 2.0 * (parts["sd"] + parts["gm"])
        trainer.optimizer.zero_grad(set_to_none=True)
        total.backward()
        trainer.optimizer.step()
        trainer.step += 1
    np.save(a.out / "teacher.npy", np.concatenate([b.teacher.numpy() for b in batches]))
    np.save(a.out / "image.npy", np.concatenate([b.target.numpy() for b in batches]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
