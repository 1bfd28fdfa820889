"""Train the depth student with the FisheyeDistill objective.

  python -m fisheye_distill.train --data 'data/train/*' --out runs/full --steps 2000

Logs one JSON line per `--log-every` steps to OUT/log.jsonl, writes OUT/student.pt (networks,
optimizer, step, sampler state, settings) every `--save-every` steps and at the end; `--resume`
continues from it. `--eval-data` scores the held-out sequences every `--eval-every` steps into
OUT/curve.jsonl (the learning curve). Under `torchrun --nproc-per-node N` it trains with
DistributedDataParallel (gloo): each process draws its own batches, gradients are averaged,
rank 0 logs and saves.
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

import os

import numpy as np
import torch
from torch import distributed as dist
from torch.nn import functional as F
from torch.nn.parallel import DistributedDataParallel

from . import losses
from .augment import augment, unflip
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
    # An ONNX init's BatchNorm given back live statistics (import_onnx.restore_batchnorm) and
    # trained in train mode, instead of frozen at the identity.
    restore_bn: bool = False
    lr: float = 1e-4
    batch: int = 4
    seed: int = 0
    # "dataset": the recording's own relative poses (synth writes exact ones; headsets track
    # theirs); "posenet": the paper's pose network, for recordings without poses.
    poses: str = "dataset"
    # Depth the untrained student starts at (the last conv's bias): a plausible room distance,
    # so that the photometric term with metric poses sees useful parallax from the first step.
    initial_depth_m: float = 2.5
    # MiDaS's multi-scale gradient matching on the normalised disparities (0: off): the term
    # that carries the teacher's edges (losses.gradient_matching_loss).
    gradient_weight: float = 0.0
    # L_sd weighted up where the teacher sees nearer than the median (losses.scale_invariant_loss;
    # 0: the plain mean).
    near_emphasis: float = 0.0
    # The teacher bent per image to the student's shape before L_sd and gradient matching
    # (losses.gamma_matched_teacher).
    match_teacher_gamma: bool = False
    # Output scales the losses are computed at (Monodepth2: all four).
    loss_scales: tuple[int, ...] = SCALES
    # Vary the network's input (augment.py): exposure, gamma, noise, blur, vignetting, flips.
    augment: bool = False
    # The depth network's weights and input in channels-last layout: the same function, about
    # 1.3x faster a step on CPU (oneDNN's convolutions prefer it; ResNet18, batch 4, 320x192).
    channels_last: bool = False
    # L_sd's penalty on the normalised differences: "mae" (MiDaS's ssimae) or "mse" (ssimse).
    sid_penalty: str = "mae"


POSE_SOURCES = ("dataset", "posenet")


@dataclasses.dataclass
class Batch:
    target: torch.Tensor  # [B,1,H,W] in [0,1]
    sources: list[torch.Tensor]  # t-k, t+k
    teacher: torch.Tensor  # [B,1,H,W], NaN where invalid
    # source_from_target [B,4,4] per source, from the recording; None without poses.
    poses: list[torch.Tensor] | None = None


def make_batch(items: list[tuple[Sequence, tuple[int, int, int]]], with_poses: bool = False) -> Batch:
    def frames(index: int) -> torch.Tensor:
        stack = np.stack([seq.images[triple[index]] for seq, triple in items])
        return torch.from_numpy(stack).float().div_(255.0).unsqueeze(1)

    def poses(index: int) -> torch.Tensor:
        stack = np.stack([seq.relative_pose(triple[1], triple[index]) for seq, triple in items])
        return torch.from_numpy(stack.astype(np.float32))

    teacher = np.stack([
        seq.teacher[triple[1]] if seq.teacher is not None
        else np.full(seq.images.shape[1:], np.nan, np.float32)
        for seq, triple in items
    ])
    return Batch(frames(1), [frames(0), frames(2)], torch.from_numpy(teacher).unsqueeze(1),
                 [poses(0), poses(2)] if with_poses else None)


def initial_logit(depth_m: float) -> float:
    """The sigmoid logit at which D = 1 / (a s + b) equals `depth_m`."""
    s = (1.0 / depth_m - DISP_B) / DISP_A
    return float(np.log(s / (1.0 - s)))


class FrozenBatchNormError(ValueError):
    pass


class Trainer:
    def __init__(self, settings: Settings, camera, init: pathlib.Path | None = None) -> None:
        if settings.poses not in POSE_SOURCES:
            raise ValueError(f"poses must be one of {POSE_SOURCES}, found {settings.poses!r}")
        self.settings = settings
        torch.manual_seed(settings.seed)
        self.depth = DepthStudent()
        self.pose = PoseNet()
        with torch.no_grad():
            for name, module in self.depth.decoder.convs.items():
                if name.startswith("dispconv_"):
                    module.conv.bias.fill_(initial_logit(settings.initial_depth_m))
        if init is not None and init.suffix == ".onnx":
            # A shipped student: BatchNorm is folded into its convs, so it stays frozen.
            from .import_onnx import student_from_onnx

            self.depth.load_state_dict(student_from_onnx(init).state_dict())
            if settings.freeze_bn == settings.restore_bn:
                raise FrozenBatchNormError(
                    f"--init {init}: an ONNX student has its BatchNorm folded into the "
                    "convolutions; train it with --freeze-bn, or with --restore-bn (live "
                    "statistics measured on the training frames), not both")
        elif settings.restore_bn:
            raise FrozenBatchNormError("--restore-bn needs an ONNX student as --init")
        elif init is not None:
            state = torch.load(init, map_location="cpu", weights_only=True)
            self.depth.load_state_dict(state["depth"])
            if "pose" in state:
                self.pose.load_state_dict(state["pose"])
        elif settings.freeze_bn:
            # The residual branches' last BN gains start at zero (networks.ResNet18): frozen from
            # scratch they would stay zero and every block would be its shortcut for good.
            raise FrozenBatchNormError(
                "--freeze-bn needs trained BatchNorm statistics and gains: start from a trained "
                "checkpoint with --init (from scratch every residual branch's gain is 0)")
        if settings.channels_last:
            self.depth.to(memory_format=torch.channels_last)
        self.warp = ViewSynthesis(camera, settings.route)
        self.depth_model: torch.nn.Module = self.depth
        self.pose_model: torch.nn.Module = self.pose
        if dist.is_available() and dist.is_initialized():
            self.depth_model = DistributedDataParallel(self.depth)
            self.pose_model = DistributedDataParallel(self.pose)
        params = list(self.depth.parameters())
        if settings.poses == "posenet":
            params += list(self.pose.parameters())
        self.optimizer = torch.optim.Adam(params, lr=settings.lr)
        self.step = 0
        self.augment_rng = torch.Generator().manual_seed(settings.seed + 7919)

    def restore_batchnorm(self, images: torch.Tensor) -> int:
        """The ONNX init's BatchNorm statistics measured on `images` (import_onnx)."""
        from .import_onnx import restore_batchnorm

        return restore_batchnorm(self.depth, images)

    def train_mode(self) -> None:
        self.depth.train()
        self.pose.train()
        if self.settings.freeze_bn:
            freeze_batchnorm(self.depth)
            freeze_batchnorm(self.pose)

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        s = self.settings
        h, w = batch.target.shape[2:]
        layout = torch.channels_last if s.channels_last else torch.contiguous_format
        if s.augment:
            net_input, flipped = augment(batch.target, self.augment_rng)
            disparities = {k: unflip(v, flipped) for k, v in self.depth_model(
                net_input.contiguous(memory_format=layout)).items()}
        else:
            disparities = self.depth_model(batch.target.contiguous(memory_format=layout))
        if s.poses == "dataset":
            if batch.poses is None:
                raise ValueError("poses = dataset but the batch carries no poses")
            poses = batch.poses
        else:
            poses = [axis_angle_to_matrix(*self.pose_model(batch.target, src))
                     for src in batch.sources]
        target_on_grid = self.warp.to_loss_grid(batch.target)
        identity = [self.warp.to_loss_grid(src) for src in batch.sources]
        teacher_depth = losses.teacher_pseudo_depth(batch.teacher)
        w_distill = losses.distillation_weight(
            self.step, s.distill_weight, period_steps=s.decay_period_steps, decay=s.decay)
        parts = {k: batch.target.new_zeros(()) for k in ("ph", "sm", "od", "sd", "gm")}
        for scale in s.loss_scales:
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
                parts["od"] = parts["od"] + losses.ordinal_loss(
                    losses.median_normalised(depth_full), teacher_depth)
            student_disparity = DISP_A * sigmoid_full + DISP_B
            teacher = (losses.gamma_matched_teacher(student_disparity, batch.teacher)
                       if s.match_teacher_gamma and (s.scale_invariant or s.gradient_weight > 0)
                       else batch.teacher)
            if s.scale_invariant:
                parts["sd"] = parts["sd"] + losses.scale_invariant_loss(
                    student_disparity, teacher, s.near_emphasis, s.sid_penalty)
            if s.gradient_weight > 0:
                parts["gm"] = parts["gm"] + losses.gradient_matching_loss(
                    student_disparity, teacher)
        parts = {k: v / len(s.loss_scales) for k, v in parts.items()}
        parts["total"] = (parts["ph"] + s.smoothness_weight * parts["sm"]
                          + w_distill * (parts["od"] + parts["sd"]
                                         + s.gradient_weight * parts["gm"]))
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

    def save(self, path: pathlib.Path, sampler_state=None) -> None:
        """Networks, optimizer, step and the sampler's state, written atomically."""
        partial = path.with_suffix(".partial")
        torch.save({"depth": self.depth.state_dict(), "pose": self.pose.state_dict(),
                    "optimizer": self.optimizer.state_dict(),
                    "settings": dataclasses.asdict(self.settings), "step": self.step,
                    "sampler": sampler_state, "augment_rng": self.augment_rng.get_state()},
                   partial)
        partial.replace(path)

    def load(self, path: pathlib.Path):
        """Continues a run saved by `save`; returns the sampler state it held."""
        state = torch.load(path, map_location="cpu", weights_only=False)
        self.depth.load_state_dict(state["depth"])
        self.pose.load_state_dict(state["pose"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.step = int(state["step"])
        if "augment_rng" in state:
            self.augment_rng.set_state(state["augment_rng"])
        return state.get("sampler")

    def predictor(self):
        """evaluate.evaluate's predict for the depth network at the training size."""
        return network_predictor(self.depth, self.settings.width_px, self.settings.height_px)


def network_predictor(network: torch.nn.Module, width_px: int, height_px: int):
    """evaluate.evaluate's predict: `network` at width_px x height_px on the service's bilinear
    resize, its disparity upsampled back to the frame, as depth."""
    import cv2

    def predict(image, cam, stem, gt):
        x = cv2.resize(image.astype(np.float32) / 255.0, (width_px, height_px),
                       interpolation=cv2.INTER_LINEAR)
        network.eval()
        with torch.no_grad():
            sigmoid = network(torch.from_numpy(x)[None, None])[0][0, 0].numpy()
        h, w = image.shape
        sigmoid = cv2.resize(sigmoid, (w, h), interpolation=cv2.INTER_LINEAR)
        return 1.0 / (DISP_A * sigmoid + DISP_B)

    return predict


def curve_record(result: dict, step: int, wall_s: float) -> dict:
    """One learning-curve line from evaluate.evaluate's result."""
    record = {"step": step, "wall_s": round(wall_s, 1),
              "abs_rel": result.get("abs_rel"), "a1": result.get("a1"),
              "wall_floor_angle_error_deg": result["wall_floor_angle_error_deg"],
              "conditions": {c: v.get("abs_rel") for c, v in result["conditions"].items()}}
    # The content metrics (evaluate.py): per surface class, depth band, depth edges, room.
    for key in ("classes", "bands", "edges", "sequences"):
        if key in result:
            record[key] = result[key]
    return record


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, Settings]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True,
                   help="ASL folder or glob (repeatable)")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--steps", type=int, required=True, help="total steps of the run")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--save-every", type=int, default=50)
    p.add_argument("--resume", action="store_true",
                   help="continue OUT/student.pt (networks, optimizer, step, sampler)")
    p.add_argument("--init", type=pathlib.Path,
                   help="start from this checkpoint's weights (a fresh optimizer and step 0), "
                   "e.g. a run at a smaller size")
    p.add_argument("--eval-data", action="append", default=[],
                   help="held-out ASL folder or glob with depth/ (repeatable)")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-frames-every", type=int, default=15,
                   help="score every Nth held-out frame")
    d = Settings()
    p.add_argument("--width", type=int, default=d.width_px)
    p.add_argument("--height", type=int, default=d.height_px)
    p.add_argument("--frame-offset", type=int, default=d.frame_offset,
                   help="t' = t +- this many frames")
    p.add_argument("--static-threshold", type=float, default=d.static_threshold)
    p.add_argument("--route", choices=ROUTES, default=d.route)
    p.add_argument("--poses", choices=POSE_SOURCES, default=d.poses,
                   help="relative poses from the recording (dataset) or the pose network")
    p.add_argument("--no-sid", action="store_true", help="drop the scale-invariant distillation")
    p.add_argument("--no-ord", action="store_true", help="drop the ordinal distillation")
    p.add_argument("--no-decay", action="store_true", help="constant distillation weights")
    p.add_argument("--distill-weight", type=float, default=d.distill_weight)
    p.add_argument("--decay-period", type=int, default=0,
                   help="steps per decay period (the paper: 10000 of ~240k, i.e. 1/24 of the "
                   "run); 0 takes steps / 24")
    p.add_argument("--initial-depth", type=float, default=d.initial_depth_m)
    p.add_argument("--freeze-bn", action="store_true",
                   help="freeze BatchNorm (the paper's setting); needs --init")
    p.add_argument("--restore-bn", action="store_true",
                   help="with an ONNX --init: measure its BatchNorm statistics on 32 training "
                   "frames and train BatchNorm live instead of frozen")
    p.add_argument("--gradient-weight", type=float, default=d.gradient_weight,
                   help="weight of the multi-scale gradient matching against the teacher "
                   "(decays with the other distillation terms; 0: off)")
    p.add_argument("--near-emphasis", type=float, default=d.near_emphasis,
                   help="weigh the scale-invariant distillation up to 1 + K x the teacher's "
                   "normalised nearness where it sees nearer than the median (0: off)")
    p.add_argument("--match-teacher-gamma", action="store_true",
                   help="bend the teacher per image (u^g, g in 0.55..1.8) to the student's shape "
                   "before the scale-invariant and gradient terms")
    p.add_argument("--loss-scales", default=",".join(str(x) for x in d.loss_scales),
                   help="output scales the losses use, e.g. 0 or 0,1,2,3")
    p.add_argument("--augment", action="store_true",
                   help="vary the network's input: exposure, gamma, noise, blur, vignetting, "
                   "flips (augment.py)")
    p.add_argument("--sid-penalty", choices=losses.SID_PENALTIES, default=d.sid_penalty,
                   help="the scale-invariant distillation's penalty: mean absolute (ssimae) or "
                   "squared (ssimse) difference of the normalised disparities")
    p.add_argument("--channels-last", action="store_true",
                   help="the depth network in channels-last layout (the same function, faster "
                   "on CPU)")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--lr-drop-at", type=float, default=0.8,
                   help="share of the run after which the learning rate is a tenth "
                   "(Monodepth2 drops it for the last quarter); 1 keeps it constant")
    p.add_argument("--batch", type=int, default=d.batch, help="per process")
    p.add_argument("--seed", type=int, default=d.seed)
    a = p.parse_args(argv)
    period = a.decay_period if a.decay_period > 0 else max(1, a.steps // 24)
    settings = Settings(
        width_px=a.width, height_px=a.height, frame_offset=a.frame_offset,
        static_threshold=a.static_threshold, route=a.route, scale_invariant=not a.no_sid,
        ordinal=not a.no_ord, decay=not a.no_decay, distill_weight=a.distill_weight,
        decay_period_steps=period, freeze_bn=a.freeze_bn, restore_bn=a.restore_bn,
        lr=a.lr, batch=a.batch,
        seed=a.seed, poses=a.poses, initial_depth_m=a.initial_depth,
        gradient_weight=a.gradient_weight, augment=a.augment, near_emphasis=a.near_emphasis,
        match_teacher_gamma=a.match_teacher_gamma, channels_last=a.channels_last,
        sid_penalty=a.sid_penalty,
        loss_scales=_parse_scales(a.loss_scales, p))
    return a, settings


def _parse_scales(text: str, parser: argparse.ArgumentParser) -> tuple[int, ...]:
    try:
        scales = tuple(sorted({int(x) for x in text.split(",") if x.strip()}))
    except ValueError:
        parser.error(f"--loss-scales: expected comma-separated scales from {SCALES}, found {text!r}")
    if not scales or any(x not in SCALES for x in scales):
        parser.error(f"--loss-scales: expected comma-separated scales from {SCALES}, found {text!r}")
    return scales


def parameter_digest(module: torch.nn.Module) -> str:
    """sha256 of every parameter's bytes, in order."""
    import hashlib

    digest = hashlib.sha256()
    for tensor in module.state_dict().values():
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def _distributed() -> tuple[int, int]:
    """(rank, world size); starts the gloo process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def main(argv: list[str]) -> int:
    args, settings = parse_args(argv)
    torch.set_num_threads(args.threads)
    rank, world = _distributed()
    roots = sorted({pathlib.Path(p) for pattern in args.data for p in glob.glob(pattern)})
    if not roots:
        print(f"no data matches {args.data}", file=sys.stderr)
        return 2
    eval_roots = sorted({pathlib.Path(p) for pattern in args.eval_data
                         for p in glob.glob(pattern)})
    if args.eval_data and not eval_roots:
        print(f"no held-out data matches {args.eval_data}", file=sys.stderr)
        return 2
    if set(roots) & set(eval_roots):
        print(f"held-out data is also training data: {sorted(set(roots) & set(eval_roots))}",
              file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    sequences = [load_sequence(r, settings.width_px, settings.height_px) for r in roots]
    if settings.poses == "dataset":
        missing = [str(s.root) for s in sequences if s.camera_from_world is None]
        if missing:
            print(f"--poses dataset: no ground-truth poses in {missing} "
                  "(mav0/state_groundtruth_estimate0/data.csv); use --poses posenet",
                  file=sys.stderr)
            return 2
    items = [(seq, t) for seq in sequences
             for t in snippets(seq, settings.frame_offset, settings.static_threshold)]
    total_frames = sum(len(s.images) for s in sequences)
    if rank == 0:
        print(f"{len(sequences)} sequences, {total_frames} frames, {len(items)} snippets after "
              f"static-frame filtering ({time.time() - started:.1f} s)", flush=True)
    try:
        trainer = Trainer(settings, sequences[0].camera, init=args.init)
    except FrozenBatchNormError as error:
        print(error, file=sys.stderr)
        return 2
    rng = random.Random(settings.seed + 1000 * rank)
    checkpoint = args.out / "student.pt"
    if args.resume and checkpoint.is_file():
        sampler = trainer.load(checkpoint)
        if sampler is not None and rank < len(sampler):
            rng.setstate(sampler[rank])
        if rank == 0:
            print(f"resumed {checkpoint} at step {trainer.step}", flush=True)
    else:
        if args.resume and rank == 0:
            print(f"--resume: no {checkpoint} yet, starting at step 0", flush=True)
        if settings.restore_bn:
            calibration = random.Random(settings.seed + 31).sample(items, min(32, len(items)))
            layers = trainer.restore_batchnorm(make_batch(calibration).target)
            if rank == 0:
                print(f"--restore-bn: {layers} BatchNorm layers measured on "
                      f"{len(calibration)} frames", flush=True)

    def sampler_states():
        if world == 1:
            return [rng.getstate()]
        states = [None] * world
        dist.all_gather_object(states, rng.getstate())
        return states

    with_poses = settings.poses == "dataset"
    if rank == 0:
        (args.out / "settings.json").write_text(json.dumps(
            {**dataclasses.asdict(settings), "data": [str(r) for r in roots],
             "eval_data": [str(r) for r in eval_roots], "init": str(args.init or ""),
             "snippets": len(items), "steps": args.steps, "processes": world}, indent=1))
    log = (args.out / "log.jsonl").open("a") if rank == 0 else None
    curve = (args.out / "curve.jsonl").open("a") if rank == 0 and eval_roots else None

    def score() -> None:
        from .evaluate import evaluate

        result = evaluate(eval_roots, trainer.predictor(), args.eval_frames_every, 20.0)
        record = curve_record(result, trainer.step, time.time() - started)
        curve.write(json.dumps(record) + "\n")
        curve.flush()
        print(f"step {trainer.step}: held-out abs_rel {record['abs_rel']:.4f}", flush=True)

    # A resumed run's clock goes on from the last logged wall time.
    previous_s = 0.0
    if args.resume and (args.out / "log.jsonl").is_file():
        lines = (args.out / "log.jsonl").read_text().splitlines()
        previous_s = float(json.loads(lines[-1])["wall_s"]) if lines else 0.0
    started = time.time() - previous_s
    while trainer.step < args.steps:
        lr = settings.lr * (0.1 if trainer.step >= args.lr_drop_at * args.steps else 1.0)
        for group in trainer.optimizer.param_groups:
            group["lr"] = lr
        batch = make_batch(rng.sample(items, settings.batch), with_poses)
        parts = trainer.train_step(batch)
        step = trainer.step
        if log is not None and (step % args.log_every == 1 or step == args.steps):
            record = {"step": step, "wall_s": round(time.time() - started, 1), "lr": lr, **parts}
            log.write(json.dumps(record) + "\n")
            log.flush()
        if step % args.save_every == 0 or step == args.steps:
            states = sampler_states()
            if rank == 0:
                trainer.save(checkpoint, states)
                # Depth-only snapshots, so that variants can be compared at equal steps.
                torch.save({"depth": trainer.depth.state_dict(), "step": step},
                           args.out / f"depth-{step:05d}.pt")
        if curve is not None and (step % args.eval_every == 0 or step == args.steps):
            score()
    if rank == 0:
        print(f"{args.steps} steps, {time.time() - started:.0f} s this process", flush=True)
    if world > 1:
        # Every replica must hold the same weights after the averaged steps: record each
        # process's parameter digest, so a run (and the test) can check it.
        digests = [None] * world
        dist.all_gather_object(digests, parameter_digest(trainer.depth))
        if rank == 0:
            (args.out / "replicas.json").write_text(json.dumps(
                {"processes": world, "digests": digests,
                 "agree": all(d == digests[0] for d in digests)}, indent=1))
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
