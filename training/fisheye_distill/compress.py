"""A light student distilled from a trained wide one (models/README.md, "The light student").

    python -m fisheye_distill.compress --wide RUNS/r18-320x192-content3/depth-00550.pt \
        --data 'DATA-*/train/*' --eval-data 'DATA-std/test/*' --out RUNS/r18w50 --steps 3000

The light student is the same network at half of every channel count (networks.WIDTHS: 1.0 GMAC
at 320x192 against 4.0), so it keeps the contract (input, output, sigmoid disparity) and every
runtime path of the service. It starts from the wide student's weights, pruned by magnitude:
in each residual stream (the channels every block of a stage adds into) and in each block's
inner convolution, the half of the channels whose folded weights have the largest L1 norm is
kept, and every convolution reading them keeps the matching input channels (Li et al.'s filter
pruning). Then it is trained on single frames against:

- the wide student's depth on the clean frame: mean |log D_light - log D_wide| over the lens
  (the wide student's output is the dense target the light one must reproduce);
- the teacher (the stand-in, or a real teacher's maps), like the wide student: the
  scale-invariant distillation and the gradient matching on the normalised disparities, weight
  `--teacher-weight`: the edges the wide student smears. `--gradient-weight` scales the
  gradient-matching part alone (the edges), `--wide-weight` the wide student's term (0 trains
  on the teacher alone).

The light student sees augmented frames (augment.py), the wide one the clean frame. BatchNorm
stays frozen (the pruned layers keep the wide student's statistics). Checkpoints carry the
optimizer and the sampler; `--resume` continues a run.
"""

from __future__ import annotations

import argparse
import glob
import json
import pathlib
import random
import sys
import time

import numpy as np
import torch

from . import losses
from .augment import augment, unflip
from .data import load_sequence
from .networks import DepthStudent, freeze_batchnorm, sigmoid_to_depth
from .train import DISP_A, DISP_B, curve_record, network_predictor


def _l1_out(weight: torch.Tensor) -> torch.Tensor:
    return weight.detach().abs().flatten(1).sum(1)


def _folded_l1(conv: torch.nn.Conv2d, bn: torch.nn.BatchNorm2d) -> torch.Tensor:
    scale = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach().abs()
    return _l1_out(conv.weight) * scale


def _top(importance: torch.Tensor, k: int) -> torch.Tensor:
    return torch.sort(torch.topk(importance, k).indices).values


def _copy_conv(dst: torch.nn.Conv2d, src: torch.nn.Conv2d, out_idx, in_idx) -> None:
    dst.weight.copy_(src.weight[out_idx][:, in_idx])
    if src.bias is not None:
        dst.bias.copy_(src.bias[out_idx])


def _copy_bn(dst: torch.nn.BatchNorm2d, src: torch.nn.BatchNorm2d, idx) -> None:
    for name in ("weight", "bias", "running_mean", "running_var"):
        getattr(dst, name).copy_(getattr(src, name)[idx])


@torch.no_grad()
def pruned(wide: DepthStudent, width: float = 0.5) -> DepthStudent:
    """A `width` student holding the wide student's largest channels (see the module doc)."""
    narrow = DepthStudent(width)
    we, ne = wide.encoder.encoder, narrow.encoder.encoder
    wide_layers = (we.layer1, we.layer2, we.layer3, we.layer4)
    narrow_layers = (ne.layer1, ne.layer2, ne.layer3, ne.layer4)
    # Residual streams: stream 0 is conv1's output, which layer1 (no downsample) adds into.
    streams = []
    for index, layer in enumerate(wide_layers):
        importance = sum(_folded_l1(block.conv2, block.bn2) for block in layer)
        if layer[0].downsample is not None:
            importance = importance + _folded_l1(layer[0].downsample[0], layer[0].downsample[1])
        if index == 0:
            importance = importance + _folded_l1(we.conv1, we.bn1)
        streams.append(_top(importance, narrow_layers[index][0].conv2.out_channels))
    all_in = torch.arange(3)
    _copy_conv(ne.conv1, we.conv1, streams[0], all_in)
    _copy_bn(ne.bn1, we.bn1, streams[0])
    previous = streams[0]
    for wide_layer, narrow_layer, stream in zip(wide_layers, narrow_layers, streams):
        for wb, nb in zip(wide_layer, narrow_layer):
            inner = _top(_folded_l1(wb.conv1, wb.bn1), nb.conv1.out_channels)
            _copy_conv(nb.conv1, wb.conv1, inner, previous)
            _copy_bn(nb.bn1, wb.bn1, inner)
            _copy_conv(nb.conv2, wb.conv2, stream, inner)
            _copy_bn(nb.bn2, wb.bn2, stream)
            if wb.downsample is not None:
                _copy_conv(nb.downsample[0], wb.downsample[0], stream, previous)
                _copy_bn(nb.downsample[1], wb.downsample[1], stream)
            previous = stream
    # The decoder: features[0] and [1] are stream 0, [2..4] streams 1..3.
    features = [streams[0], streams[0], streams[1], streams[2], streams[3]]
    wc, nc = wide.decoder.convs, narrow.decoder.convs
    y = features[4]
    for i in range(4, -1, -1):
        k0 = f"upconv_{i}_0"
        out0 = _top(_l1_out(wc[k0].conv.weight), nc[k0].conv.out_channels)
        _copy_conv(nc[k0].conv, wc[k0].conv, out0, y)
        k1 = f"upconv_{i}_1"
        in1 = out0
        if i > 0:
            in1 = torch.cat([out0, features[i - 1] + wc[k0].conv.out_channels])
        out1 = _top(_l1_out(wc[k1].conv.weight), nc[k1].conv.out_channels)
        _copy_conv(nc[k1].conv, wc[k1].conv, out1, in1)
        key = f"dispconv_{i}"
        if key in nc:
            _copy_conv(nc[key].conv, wc[key].conv, torch.arange(1), out1)
        y = out1
    return narrow


def distillation_losses(narrow_sigmoid: torch.Tensor, wide_sigmoid: torch.Tensor,
                        teacher: torch.Tensor, teacher_weight: float, wide_weight: float = 1.0,
                        gradient_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """The compression losses (module doc) at the network's size; `teacher` NaN off the lens."""
    valid = torch.isfinite(teacher)
    log_gap = (torch.log(sigmoid_to_depth(narrow_sigmoid))
               - torch.log(sigmoid_to_depth(wide_sigmoid))).abs()
    parts = {"wide": log_gap[valid].mean() if valid.any() else log_gap.mean()}
    disparity = DISP_A * narrow_sigmoid + DISP_B
    parts["sd"] = losses.scale_invariant_loss(disparity, teacher)
    parts["gm"] = losses.gradient_matching_loss(disparity, teacher)
    parts["total"] = (wide_weight * parts["wide"]
                      + teacher_weight * (parts["sd"] + gradient_weight * parts["gm"]))
    return parts


def load_wide(path: pathlib.Path) -> DepthStudent:
    """A wide student from a training checkpoint or a shipped ONNX file."""
    if path.suffix == ".onnx":
        from .import_onnx import student_from_onnx

        wide = student_from_onnx(path)
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
        wide = DepthStudent(float(state.get("width", 1.0)))
        wide.load_state_dict(state["depth"])
    wide.eval()
    for p in wide.parameters():
        p.requires_grad_(False)
    return wide


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--wide", type=pathlib.Path, required=True,
                   help="the trained wide student (checkpoint .pt or .onnx)")
    p.add_argument("--data", action="append", required=True, help="training folders (globs)")
    p.add_argument("--eval-data", action="append", default=[], help="held-out folders (globs)")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--width", type=float, default=0.5)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--lr-drop-at", type=float, default=0.8, help="x0.1 after this share of steps")
    p.add_argument("--teacher-weight", type=float, default=0.5)
    p.add_argument("--wide-weight", type=float, default=1.0,
                   help="weight of the wide student's term (0: the teacher alone)")
    p.add_argument("--decoder-lr-scale", type=float, default=1.0,
                   help="the decoder learns at this multiple of --lr (the encoder at --lr)")
    p.add_argument("--gradient-weight", type=float, default=1.0,
                   help="multiplies the gradient matching (the edges) inside the teacher's term")
    p.add_argument("--image-width", type=int, default=320)
    p.add_argument("--image-height", type=int, default=192)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-every", type=int, default=50)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-frames-every", type=int, default=15)
    p.add_argument("--init", type=pathlib.Path,
                   help="start from this light checkpoint instead of the pruned wide student")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--max-frames", type=int, help="per sequence (tests)")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    roots = sorted({pathlib.Path(x) for g in a.data for x in glob.glob(g)})
    eval_roots = sorted({pathlib.Path(x) for g in a.eval_data for x in glob.glob(g)})
    if not roots:
        print(f"no data matches {a.data}", file=sys.stderr)
        return 2
    if set(roots) & set(eval_roots):
        print("held-out data is also training data", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    sequences = [load_sequence(r, a.image_width, a.image_height, max_frames=a.max_frames)
                 for r in roots]
    missing = [str(s.root) for s in sequences if s.teacher is None]
    if missing:
        print(f"no teacher maps in {missing} (mav0/cam0/teacher)", file=sys.stderr)
        return 2
    items = [(seq, t) for seq in sequences for t in range(len(seq.images))]
    print(f"{len(sequences)} sequences, {len(items)} frames ({time.time() - started:.1f} s)",
          flush=True)
    wide = load_wide(a.wide)
    narrow = pruned(wide, a.width)
    if a.init is not None:
        state = torch.load(a.init, map_location="cpu", weights_only=True)
        if float(state.get("width", 1.0)) != a.width:
            print(f"--init {a.init}: width {state.get('width', 1.0)}, expected {a.width}",
                  file=sys.stderr)
            return 2
        narrow.load_state_dict(state["depth"])
    # One group as before, or the decoder apart at its own rate (--decoder-lr-scale).
    groups = ([{"params": narrow.parameters(), "scale": 1.0}] if a.decoder_lr_scale == 1.0 else
              [{"params": narrow.encoder.parameters(), "scale": 1.0},
               {"params": narrow.decoder.parameters(), "scale": a.decoder_lr_scale}])
    optimizer = torch.optim.Adam(groups, lr=a.lr)
    rng = random.Random(a.seed)
    augment_rng = torch.Generator().manual_seed(a.seed + 7919)
    step = 0
    checkpoint = a.out / "student.pt"
    if a.resume and checkpoint.is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        narrow.load_state_dict(state["depth"])
        optimizer.load_state_dict(state["optimizer"])
        step = int(state["step"])
        rng.setstate(state["sampler"])
        augment_rng.set_state(state["augment_rng"])
        print(f"resumed {checkpoint} at step {step}", flush=True)
    settings = {**{k: str(v) if isinstance(v, pathlib.Path) else v for k, v in vars(a).items()},
                "data": [str(r) for r in roots], "eval_data": [str(r) for r in eval_roots],
                "frames": len(items)}
    (a.out / "settings.json").write_text(json.dumps(settings, indent=1))
    log = (a.out / "log.jsonl").open("a")
    curve = (a.out / "curve.jsonl").open("a") if eval_roots else None
    previous_s = 0.0
    if a.resume and (a.out / "log.jsonl").is_file():
        lines = (a.out / "log.jsonl").read_text().splitlines()
        previous_s = float(json.loads(lines[-1])["wall_s"]) if lines else 0.0
    started = time.time() - previous_s

    def save() -> None:
        partial = checkpoint.with_suffix(".partial")
        torch.save({"depth": narrow.state_dict(), "width": a.width,
                    "optimizer": optimizer.state_dict(), "step": step,
                    "sampler": rng.getstate(), "augment_rng": augment_rng.get_state()}, partial)
        partial.replace(checkpoint)
        torch.save({"depth": narrow.state_dict(), "width": a.width, "step": step},
                   a.out / f"depth-{step:05d}.pt")

    def score() -> None:
        from .evaluate import evaluate

        result = evaluate(eval_roots, network_predictor(narrow, a.image_width, a.image_height),
                          a.eval_frames_every, 20.0)
        record = curve_record(result, step, time.time() - started)
        curve.write(json.dumps(record) + "\n")
        curve.flush()
        print(f"step {step}: held-out abs_rel {record['abs_rel']:.4f}", flush=True)

    if curve is not None and step == 0:
        score()
    while step < a.steps:
        lr = a.lr * (0.1 if step >= a.lr_drop_at * a.steps else 1.0)
        for group in optimizer.param_groups:
            group["lr"] = lr * group.get("scale", 1.0)
        chosen = rng.sample(items, a.batch)
        frames = torch.from_numpy(np.stack([s.images[t] for s, t in chosen])).float()
        frames = frames.div_(255.0).unsqueeze(1)
        teacher = torch.from_numpy(np.stack([s.teacher[t] for s, t in chosen])).unsqueeze(1)
        narrow.train()
        freeze_batchnorm(narrow)
        net_input, flipped = augment(frames, augment_rng)
        narrow_sigmoid = unflip(narrow(net_input)[0], flipped)
        if a.wide_weight == 0.0:
            # The teacher alone: the wide student is not run (its term is logged as 0).
            wide_sigmoid = narrow_sigmoid.detach()
        else:
            with torch.no_grad():
                wide_sigmoid = wide(frames)[0]
        parts = distillation_losses(narrow_sigmoid, wide_sigmoid, teacher, a.teacher_weight,
                                    a.wide_weight, a.gradient_weight)
        optimizer.zero_grad(set_to_none=True)
        parts["total"].backward()
        optimizer.step()
        step += 1
        if step % a.log_every == 1 or step == a.steps:
            record = {"step": step, "wall_s": round(time.time() - started, 1), "lr": lr,
                      **{k: float(v.detach()) for k, v in parts.items()}}
            log.write(json.dumps(record) + "\n")
            log.flush()
        if step % a.save_every == 0 or step == a.steps:
            save()
        if curve is not None and (step % a.eval_every == 0 or step == a.steps):
            score()
    print(f"{a.steps} steps, {time.time() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
