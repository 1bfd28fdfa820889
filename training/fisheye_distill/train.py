"""Train the depth student with the FisheyeDistill objective.

  python -m fisheye_distill.train --data 'data/train/*' --out runs/full --steps 2000

Logs one JSON line per `--log-every` steps to OUT/log.jsonl and writes OUT/student.pt (the
depth network's state dict and the settings) at the end and every `--save-every` steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import pathlib
import random
import sys
import time

import numpy as np
import torch
from torch.nn import functional as F

from . import losses
from .data import Sequence, load_sequence, snippets
from .networks import (
    DISP_A,
    DISP_B,
    SCALES,
    DepthStudent,
    PoseNet,
    axis_angle_to_matrix,
    freeze_batchnorm,
    sigmoid_to_depth,
)
from .warp import ROUTES, ViewSynthesis


@dataclasses.dataclass
class Settings:
    width_px: int = 160
    height_px: int = 96
    frame_offset: int = 3
    static_threshold: float = 0.004
    route: str = "ray-table"
    scale_invariant: bool = True
    ordinal: bool = True
    decay: bool = True
    distill_weight: float = 1.0
    decay_period_steps: int = losses.DECAY_PERIOD_STEPS
    smoothness_weight: float = losses.SMOOTHNESS_WEIGHT
    freeze_bn: bool = False
    lr: float = 1e-4
    batch: int = 4
    seed: int = 0


@dataclasses.dataclass
class Batch:
    target: torch.Tensor  # [B,1,H,W] in [0,1]
    sources: list[torch.Tensor]  # t-1, t+1
    teacher: torch.Tensor  # [B,1,H,W], NaN where invalid


def make_batch(items: list[tuple[Sequence, tuple[int, int, int]]]) -> Batch:
    def frames(index: int) -> torch.Tensor:
        stack = np.stack([seq.images[triple[index]] for seq, triple in items])
        return torch.from_numpy(stack).float().div_(255.0).unsqueeze(1)

    teacher = np.stack([
        seq.teacher[triple[1]] if seq.teacher is not None
        else np.full(seq.images.shape[1:], np.nan, np.float32)
        for seq, triple in items
    ])
    return Batch(frames(1), [frames(0), frames(2)], torch.from_numpy(teacher).unsqueeze(1))


class Trainer:
    def __init__(self, settings: Settings, camera) -> None:
        self.settings = settings
        torch.manual_seed(settings.seed)
        self.depth = DepthStudent()
        self.pose = PoseNet()
        self.warp = ViewSynthesis(camera, settings.route)
        params = [p for p in list(self.depth.parameters()) + list(self.pose.parameters())]
        self.optimizer = torch.optim.Adam(params, lr=settings.lr)
        self.step = 0

    def train_mode(self) -> None:
        self.depth.train()
        self.pose.train()
        if self.settings.freeze_bn:
            freeze_batchnorm(self.depth)
            freeze_batchnorm(self.pose)

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        s = self.settings
        h, w = batch.target.shape[2:]
        disparities = self.depth(batch.target)
        poses = [axis_angle_to_matrix(*self.pose(batch.target, src)) for src in batch.sources]
        target_on_grid = self.warp.to_loss_grid(batch.target)
        identity = [self.warp.to_loss_grid(src) for src in batch.sources]
        teacher_depth = losses.teacher_pseudo_depth(batch.teacher)
        w_distill = losses.distillation_weight(
            self.step, s.distill_weight, period_steps=s.decay_period_steps, decay=s.decay)
        parts = {k: batch.target.new_zeros(()) for k in ("ph", "sm", "od", "sd")}
        for scale in SCALES:
            sigmoid = disparities[scale]
            # Monodepth2: each scale's disparity is upsampled to the input size, so all scales
            # are judged against the full-resolution images.
            sigmoid_full = F.interpolate(sigmoid, size=(h, w), mode="bilinear",
                                         align_corners=False)
            depth_full = sigmoid_to_depth(sigmoid_full)
            warped, valid = zip(*(self.warp(src, depth_full, pose)
                                  for src, pose in zip(batch.sources, poses)))
            parts["ph"] = parts["ph"] + losses.min_reprojection_loss(
                target_on_grid, list(warped), list(valid), identity, self.warp.target_valid)
            image_at_scale = F.interpolate(batch.target, size=sigmoid.shape[2:], mode="area")
            disparity = DISP_A * sigmoid + DISP_B
            parts["sm"] = parts["sm"] + losses.smoothness_loss(disparity, image_at_scale) / 2**scale
            if s.ordinal:
                parts["od"] = parts["od"] + losses.ordinal_loss(depth_full, teacher_depth)
            if s.scale_invariant:
                parts["sd"] = parts["sd"] + losses.scale_invariant_loss(
                    DISP_A * sigmoid_full + DISP_B, batch.teacher)
        parts = {k: v / len(SCALES) for k, v in parts.items()}
        parts["total"] = (parts["ph"] + s.smoothness_weight * parts["sm"]
                          + w_distill * (parts["od"] + parts["sd"]))
        parts["w_distill"] = torch.tensor(w_distill)
        return parts

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.train_mode()
        parts = self.losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        parts["total"].backward()
        self.optimizer.step()
        self.step += 1
        return {k: float(v.detach()) for k, v in parts.items()}

    def save(self, path: pathlib.Path) -> None:
        torch.save({"depth": self.depth.state_dict(), "pose": self.pose.state_dict(),
                    "settings": dataclasses.asdict(self.settings), "step": self.step}, path)


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, Settings]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True,
                   help="ASL folder or glob (repeatable)")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--save-every", type=int, default=50)
    d = Settings()
    p.add_argument("--width", type=int, default=d.width_px)
    p.add_argument("--height", type=int, default=d.height_px)
    p.add_argument("--frame-offset", type=int, default=d.frame_offset,
                   help="t' = t +- this many frames")
    p.add_argument("--static-threshold", type=float, default=d.static_threshold)
    p.add_argument("--route", choices=ROUTES, default=d.route)
    p.add_argument("--no-sid", action="store_true", help="drop the scale-invariant distillation")
    p.add_argument("--no-ord", action="store_true", help="drop the ordinal distillation")
    p.add_argument("--no-decay", action="store_true", help="constant distillation weights")
    p.add_argument("--distill-weight", type=float, default=d.distill_weight)
    p.add_argument("--decay-period", type=int, default=d.decay_period_steps,
                   help="steps per decay period (the paper: 10000)")
    p.add_argument("--freeze-bn", action="store_true")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--seed", type=int, default=d.seed)
    a = p.parse_args(argv)
    settings = Settings(
        width_px=a.width, height_px=a.height, frame_offset=a.frame_offset,
        static_threshold=a.static_threshold, route=a.route, scale_invariant=not a.no_sid,
        ordinal=not a.no_ord, decay=not a.no_decay, distill_weight=a.distill_weight,
        decay_period_steps=a.decay_period, freeze_bn=a.freeze_bn, lr=a.lr, batch=a.batch,
        seed=a.seed)
    return a, settings


def main(argv: list[str]) -> int:
    args, settings = parse_args(argv)
    torch.set_num_threads(args.threads)
    roots = sorted({pathlib.Path(p) for pattern in args.data for p in glob.glob(pattern)})
    if not roots:
        print(f"no data matches {args.data}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    sequences = [load_sequence(r, settings.width_px, settings.height_px) for r in roots]
    items = [(seq, t) for seq in sequences
             for t in snippets(seq, settings.frame_offset, settings.static_threshold)]
    total_frames = sum(len(s.images) for s in sequences)
    print(f"{len(sequences)} sequences, {total_frames} frames, {len(items)} snippets after "
          f"static-frame filtering ({time.time() - started:.1f} s)", flush=True)
    trainer = Trainer(settings, sequences[0].camera)
    rng = random.Random(settings.seed)
    (args.out / "settings.json").write_text(json.dumps(
        {**dataclasses.asdict(settings), "data": [str(r) for r in roots],
         "snippets": len(items), "steps": args.steps}, indent=1))
    log = (args.out / "log.jsonl").open("a")
    started = time.time()
    for step in range(args.steps):
        batch = make_batch(rng.sample(items, settings.batch))
        parts = trainer.train_step(batch)
        if step % args.log_every == 0 or step == args.steps - 1:
            record = {"step": trainer.step, "wall_s": round(time.time() - started, 1), **parts}
            log.write(json.dumps(record) + "\n")
            log.flush()
        if trainer.step % args.save_every == 0:
            trainer.save(args.out / "student.pt")
            # Depth-only snapshots, so that variants cut short can be compared at equal steps.
            torch.save({"depth": trainer.depth.state_dict(), "step": trainer.step},
                       args.out / f"depth-{trainer.step:05d}.pt")
    trainer.save(args.out / "student.pt")
    print(f"{args.steps} steps in {time.time() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
