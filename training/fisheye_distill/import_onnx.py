"""A shipped student's ONNX file back into the training network, so a new run can start from the
weights the service runs instead of from scratch (`train --init models/student-r18-320x192.onnx`).

The ONNX graph (export.build_onnx) holds BatchNorm folded into the convolutions: each conv's
weight is `w * g / sqrt(v + eps)` and its bias `beta - m * g / sqrt(v + eps)`. Here the folded
weight goes back into the conv and the folded bias into the BatchNorm after it, whose statistics
are set to the identity (mean 0, variance 1 - eps, gain 1), so the network in eval mode computes
exactly what the file computes. Its BatchNorm layers must then stay frozen (their statistics are
not the activations' statistics any more), or be given back their statistics first:
`restore_batchnorm` measures each BatchNorm's input on a few frames and sets gain, bias and
running statistics so that the same function comes out, now normalising live in train mode
(`train --init FILE.onnx --restore-bn`).

Only scale 0's disparity head is in the file; the heads of scales 1-3 keep their fresh
initialisation (`train --loss-scales 0` leaves them out of the loss).

  python -m fisheye_distill.import_onnx models/student-r18-320x192.onnx --out init.pt
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from .networks import WIDTHS, DepthStudent


class StudentImportError(ValueError):
    """The file is not a student this module can read (names the file and the tensor)."""


def _initialisers(model: onnx.ModelProto) -> dict[str, np.ndarray]:
    """Float32 initialisers by name; float16-stored ones (`<name>.fp16` + Cast) and int8-stored
    ones (`<name>.int8` times `<name>.scale`, export.store_weights_int8) under `<name>`."""
    out, int8 = {}, {}
    for init in model.graph.initializer:
        array = numpy_helper.to_array(init)
        name = init.name
        if name.endswith(".int8"):
            int8[name[: -len(".int8")]] = array
            continue
        if name.endswith(".fp16"):
            name = name[: -len(".fp16")]
        out[name] = array.astype(np.float32)
    for name, q in int8.items():
        scale = out.pop(f"{name}.scale", None)
        if scale is None:
            raise StudentImportError(f"int8 weight `{name}.int8` has no `{name}.scale`")
        out[name] = q.astype(np.float32) * scale
    return out


def _width(weights: dict[str, np.ndarray], path: pathlib.Path) -> float:
    """The student's width multiplier, from its first conv's output channels (64 per unit)."""
    first = weights.get("encoder.encoder.conv1.weight")
    if first is None:
        raise StudentImportError(f"{path}: no tensor `encoder.encoder.conv1.weight` (not a student)")
    width = first.shape[0] / 64
    if width not in WIDTHS:
        raise StudentImportError(f"{path}: `encoder.encoder.conv1.weight` has {first.shape[0]} "
                                 f"output channels, expected 64 x one of {WIDTHS}")
    return width


def student_from_onnx(path: pathlib.Path) -> DepthStudent:
    """The DepthStudent whose eval-mode scale-0 output equals the file's output."""
    try:
        model = onnx.load(str(path))
    except Exception as error:  # onnx raises several types for a corrupt file
        raise StudentImportError(f"{path}: not an ONNX model ({error})") from error
    weights = _initialisers(model)
    student = DepthStudent(_width(weights, path))
    state = student.state_dict()
    eps = {name: m.eps for name, m in student.named_modules()
           if isinstance(m, torch.nn.BatchNorm2d)}

    def take(name: str, shape: torch.Size) -> torch.Tensor:
        if name not in weights:
            raise StudentImportError(f"{path}: no initialiser `{name}` (expected the student of "
                               "fisheye_distill.export)")
        array = weights[name]
        if tuple(array.shape) != tuple(shape):
            raise StudentImportError(f"{path}: initialiser `{name}` has shape {tuple(array.shape)}, "
                               f"expected {tuple(shape)}")
        return torch.from_numpy(array.copy())

    new_state = {}
    for key, tensor in state.items():
        module, _, field = key.rpartition(".")
        if module in eps:
            # A BatchNorm: its conv is the sibling named conv<N> (or downsample.0 for
            # downsample.1); the folded bias of that conv goes here.
            conv = _conv_of_bn(module)
            if field == "bias":
                new_state[key] = take(f"{conv}.bias", tensor.shape)
            elif field == "weight":
                new_state[key] = torch.ones_like(tensor)
            elif field == "running_mean":
                new_state[key] = torch.zeros_like(tensor)
            elif field == "running_var":
                new_state[key] = torch.full_like(tensor, 1.0 - eps[module])
            else:  # num_batches_tracked
                new_state[key] = tensor
        elif module.startswith("decoder.convs.dispconv_") and not module.startswith(
                "decoder.convs.dispconv_0"):
            new_state[key] = tensor  # not in the file: scale 0 only
        elif module.startswith("decoder.convs."):
            # The decoder's ConvBlock / Conv3x3 wrap their conv as `.conv`; the file names the
            # block (decoder.convs.upconv_4_0.weight).
            new_state[key] = take(f"{module.removesuffix('.conv')}.{field}", tensor.shape)
        else:
            new_state[key] = take(key, tensor.shape)
    student.load_state_dict(new_state)
    return student


def restore_batchnorm(student: DepthStudent, images: torch.Tensor) -> int:
    """Gives an imported student (identity BatchNorm after folded convs) BatchNorm layers that
    normalise by their input's statistics and compute the same function: per channel, mean mu
    and variance var of the BatchNorm's input over `images` ([N,1|3,H,W] network inputs); then
    gain sqrt(var + eps), bias b + mu, running mean mu and running variance var, so that
    (x - mu) / sqrt(var + eps) * sqrt(var + eps) + b + mu = x + b. Returns the layers set."""
    layers = {name: m for name, m in student.named_modules()
              if isinstance(m, torch.nn.BatchNorm2d)}
    stats: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def hook(name: str):
        def record(_module, inputs, _output) -> None:
            x = inputs[0].detach().double()
            stats[name] = (x.mean(dim=(0, 2, 3)), x.var(dim=(0, 2, 3), unbiased=False))
        return record

    handles = [m.register_forward_hook(hook(name)) for name, m in layers.items()]
    was_training = student.training
    student.eval()
    try:
        with torch.no_grad():
            student(images)
    finally:
        for handle in handles:
            handle.remove()
        student.train(was_training)
    with torch.no_grad():
        for name, m in layers.items():
            mean, var = stats[name]
            m.weight.copy_(torch.sqrt(var + m.eps).float())
            m.bias.add_(mean.float())
            m.running_mean.copy_(mean.float())
            m.running_var.copy_(var.float())
    return len(layers)


def _conv_of_bn(bn: str) -> str:
    if bn.endswith("downsample.1"):
        return bn[: -len("1")] + "0"
    head, _, last = bn.rpartition(".")
    if not last.startswith("bn"):
        raise StudentImportError(f"unexpected BatchNorm name {bn}")
    return f"{head}.conv{last[2:]}"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("onnx", type=pathlib.Path)
    p.add_argument("--out", type=pathlib.Path, required=True, help="checkpoint with `depth`")
    a = p.parse_args(argv)
    try:
        student = student_from_onnx(a.onnx)
    except StudentImportError as error:
        print(error, file=sys.stderr)
        return 2
    torch.save({"depth": student.state_dict(), "step": 0, "from_onnx": str(a.onnx)}, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
