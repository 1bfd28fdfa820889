#!/usr/bin/env python3
"""Generate the depth student as ONNX, and the tiny test models.

THE WEIGHTS ARE UNTRAINED. They are drawn from a seeded He-normal initialisation, so the
model's output is NOT a depth estimate: it is for timing and plumbing only. The architecture,
shapes, operator set and MAC count are those of the Monodepth2 ResNet18 depth network that
FisheyeDistill uses as its student, so inference cost and the input/output contract match a
trained model exactly; to run a trained model, export it with the same contract and point the
config at it.

Contract (see models/README.md):
  input  `image`      float32 [1,3,384,640] (or [1,1,384,640] for the 1-channel tiny model),
                      values in [0,1]; a gray frame is replicated to 3 channels. The
                      Monodepth2 normalisation (x - 0.45) / 0.225 happens inside the graph.
  output `disparity`  float32 [1,1,384,640], sigmoid output s in (0,1);
                      depth D = 1 / (a*s + b), a = 9.99, b = 0.01 (D in [0.1, 100]).

Only the `onnx` package and numpy are used (no torch). Generation is deterministic: the same
command writes the same bytes.

  python models/make_student.py --out models/student-r18-untrained.onnx
  python models/make_student.py --tiny --out tests/fixtures/models/tiny-student.onnx
  python models/make_student.py --fixtures tests/fixtures/models
"""

from __future__ import annotations

import argparse
import hashlib
import pathlib
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
HEIGHT_PX = 384
WIDTH_PX = 640
BN_EPS = 1e-5
# Monodepth2's ResnetEncoder normalises with these two scalars, not per-channel ImageNet stats.
NORM_MEAN = 0.45
NORM_STD = 0.225
NUM_CH_ENC = [64, 64, 128, 256, 512]
NUM_CH_DEC = [16, 32, 64, 128, 256]
# Gain on the last BN of each residual branch: keeps the residual sum's variance growth mild
# (untrained torchvision nets often zero it; zero would make the blocks identities).
RESIDUAL_BRANCH_GAIN = 0.5


class GraphBuilder:
    """Collects nodes and initialisers, tracks tensor shapes and counts Conv MACs."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.macs = 0
        self._count = 0

    def _fresh(self, stem: str) -> str:
        self._count += 1
        return f"{stem}_{self._count}"

    def const(self, name: str, array: np.ndarray) -> str:
        self.initializers.append(numpy_helper.from_array(array, name))
        self.shapes[name] = tuple(array.shape)
        return name

    def node(self, op: str, inputs: list[str], shape: tuple[int, ...], stem: str, **attrs) -> str:
        out = self._fresh(stem)
        self.nodes.append(helper.make_node(op, inputs, [out], name=out, **attrs))
        self.shapes[out] = shape
        return out

    # --- layers -----------------------------------------------------------------------------

    def conv(
        self,
        x: str,
        name: str,
        weight: np.ndarray,
        bias: np.ndarray,
        stride: int = 1,
        pad: int = 0,
    ) -> str:
        n, c_in, h, w = self.shapes[x]
        c_out, c_in_w, kh, kw = weight.shape
        assert c_in == c_in_w, (name, c_in, c_in_w)
        h_out = (h + 2 * pad - kh) // stride + 1
        w_out = (w + 2 * pad - kw) // stride + 1
        self.macs += h_out * w_out * c_out * c_in * kh * kw
        wname = self.const(f"{name}.weight", weight.astype(np.float32))
        bname = self.const(f"{name}.bias", bias.astype(np.float32))
        return self.node(
            "Conv",
            [x, wname, bname],
            (n, c_out, h_out, w_out),
            name,
            kernel_shape=[kh, kw],
            strides=[stride, stride],
            pads=[pad, pad, pad, pad],
        )

    def he_weight(self, c_out: int, c_in: int, k: int, gain: float = 2.0) -> np.ndarray:
        fan_in = c_in * k * k
        std = np.sqrt(gain / fan_in)
        return (self.rng.standard_normal((c_out, c_in, k, k)) * std).astype(np.float32)

    def small_bias(self, c_out: int, scale: float = 0.01) -> np.ndarray:
        return (self.rng.standard_normal(c_out) * scale).astype(np.float32)

    def conv_bn(
        self, x: str, name: str, bn_name: str, c_out: int, k: int, stride: int, pad: int,
        bn_gain: float = 1.0,
    ) -> str:
        """Bias-free conv followed by an (eval-mode) BatchNorm, folded into one Conv."""
        c_in = self.shapes[x][1]
        weight = self.he_weight(c_out, c_in, k)
        gamma = bn_gain * (1.0 + 0.05 * self.rng.standard_normal(c_out))
        beta = 0.01 * self.rng.standard_normal(c_out)
        running_mean = 0.01 * self.rng.standard_normal(c_out)
        running_var = self.rng.uniform(0.9, 1.1, c_out)
        scale = gamma / np.sqrt(running_var + BN_EPS)
        folded_weight = weight * scale[:, None, None, None]
        folded_bias = beta - running_mean * scale
        del bn_name  # the BN's own parameters live on in the folded conv
        return self.conv(x, name, folded_weight, folded_bias, stride=stride, pad=pad)

    def relu(self, x: str) -> str:
        return self.node("Relu", [x], self.shapes[x], "relu")

    def elu(self, x: str) -> str:
        return self.node("Elu", [x], self.shapes[x], "elu", alpha=1.0)

    def sigmoid(self, x: str, out: str | None = None) -> str:
        if out is None:
            return self.node("Sigmoid", [x], self.shapes[x], "sigmoid")
        self.nodes.append(helper.make_node("Sigmoid", [x], [out], name=out))
        self.shapes[out] = self.shapes[x]
        return out

    def add(self, a: str, b: str) -> str:
        assert self.shapes[a] == self.shapes[b], (self.shapes[a], self.shapes[b])
        return self.node("Add", [a, b], self.shapes[a], "add")

    def maxpool(self, x: str) -> str:
        n, c, h, w = self.shapes[x]
        shape = (n, c, (h + 2 - 3) // 2 + 1, (w + 2 - 3) // 2 + 1)
        return self.node(
            "MaxPool", [x], shape, "maxpool", kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1]
        )

    def reflect_pad1(self, x: str) -> str:
        n, c, h, w = self.shapes[x]
        if "pads_reflect_1" not in self.shapes:
            self.const("pads_reflect_1", np.array([0, 0, 1, 1, 0, 0, 1, 1], dtype=np.int64))
        return self.node("Pad", [x, "pads_reflect_1"], (n, c, h + 2, w + 2), "pad", mode="reflect")

    def upsample2x(self, x: str) -> str:
        """Nearest 2x, as torch F.interpolate(scale_factor=2, mode="nearest") exports it."""
        n, c, h, w = self.shapes[x]
        if "scales_2x" not in self.shapes:
            self.const("scales_2x", np.array([1.0, 1.0, 2.0, 2.0], dtype=np.float32))
        return self.node(
            "Resize",
            [x, "", "scales_2x"],
            (n, c, 2 * h, 2 * w),
            "upsample",
            mode="nearest",
            coordinate_transformation_mode="asymmetric",
            nearest_mode="floor",
        )

    def concat(self, xs: list[str]) -> str:
        n, _, h, w = self.shapes[xs[0]]
        c = sum(self.shapes[x][1] for x in xs)
        return self.node("Concat", xs, (n, c, h, w), "concat", axis=1)

    def normalise(self, x: str) -> str:
        mean = self.const("normalise.mean", np.array(NORM_MEAN, dtype=np.float32))
        std = self.const("normalise.std", np.array(NORM_STD, dtype=np.float32))
        centred = self.node("Sub", [x, mean], self.shapes[x], "normalise_sub")
        return self.node("Div", [centred, std], self.shapes[x], "normalise_div")

    def conv_block(self, x: str, name: str, c_out: int) -> str:
        """Monodepth2 ConvBlock: ReflectionPad2d(1), 3x3 conv with bias, ELU."""
        c_in = self.shapes[x][1]
        y = self.conv(
            self.reflect_pad1(x), name, self.he_weight(c_out, c_in, 3), self.small_bias(c_out)
        )
        return self.elu(y)

    # --- model ------------------------------------------------------------------------------

    def basic_block(self, x: str, prefix: str, c_out: int, stride: int) -> str:
        c_in = self.shapes[x][1]
        y = self.conv_bn(x, f"{prefix}.conv1", f"{prefix}.bn1", c_out, 3, stride, 1)
        y = self.relu(y)
        y = self.conv_bn(
            y, f"{prefix}.conv2", f"{prefix}.bn2", c_out, 3, 1, 1, bn_gain=RESIDUAL_BRANCH_GAIN
        )
        if stride != 1 or c_in != c_out:
            shortcut = self.conv_bn(
                x, f"{prefix}.downsample.0", f"{prefix}.downsample.1", c_out, 1, stride, 0,
                bn_gain=np.sqrt(0.5),
            )
        else:
            shortcut = x
        return self.relu(self.add(y, shortcut))


def add_graph_output(b: GraphBuilder, tensor: str) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info(tensor, TensorProto.FLOAT, list(b.shapes[tensor]))


def finish(
    b: GraphBuilder,
    graph_name: str,
    inputs: list[onnx.ValueInfoProto],
    outputs: list[onnx.ValueInfoProto],
    doc: str,
) -> onnx.ModelProto:
    graph = helper.make_graph(b.nodes, graph_name, inputs, outputs, b.initializers, doc_string=doc)
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="fisheye-depth models/make_student.py",
        producer_version="1",
        doc_string=doc,
    )
    # Pin the IR version so the bytes do not depend on the installed onnx release.
    model.ir_version = 8
    onnx.checker.check_model(model, full_check=True)
    return model


def image_input(channels: int = 3) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info(
        "image", TensorProto.FLOAT, [1, channels, HEIGHT_PX, WIDTH_PX]
    )


UNTRAINED_DOC = (
    "UNTRAINED Monodepth2-style ResNet18 depth student (seeded random weights): for timing and "
    "plumbing only, its output is not depth. Input image float32 [1,3,384,640] in [0,1], "
    "normalised inside the graph as (x-0.45)/0.225. Output disparity float32 [1,1,384,640], "
    "sigmoid s; depth = 1/(9.99*s + 0.01)."
)


def build_student(seed: int = 20240613) -> tuple[onnx.ModelProto, int]:
    """ResNet18 encoder + Monodepth2 depth decoder, scale-0 disparity only."""
    b = GraphBuilder(np.random.default_rng(seed))
    b.shapes["image"] = (1, 3, HEIGHT_PX, WIDTH_PX)
    x = b.normalise("image")

    # Encoder: features[0] after conv1/bn1/relu (1/2), then layer1..layer4 (1/4 .. 1/32).
    features = []
    y = b.relu(b.conv_bn(x, "encoder.encoder.conv1", "encoder.encoder.bn1", 64, 7, 2, 3))
    features.append(y)
    y = b.maxpool(y)
    for layer, (c_out, stride) in enumerate([(64, 1), (128, 2), (256, 2), (512, 2)], start=1):
        for block in range(2):
            y = b.basic_block(
                y, f"encoder.encoder.layer{layer}.{block}", c_out, stride if block == 0 else 1
            )
        features.append(y)
    for feat, c in zip(features, NUM_CH_ENC):
        assert b.shapes[feat][1] == c

    # Depth decoder with skips.
    y = features[-1]
    for i in range(4, -1, -1):
        y = b.conv_block(y, f"decoder.convs.upconv_{i}_0", NUM_CH_DEC[i])
        y = b.upsample2x(y)
        if i > 0:
            y = b.concat([y, features[i - 1]])
        y = b.conv_block(y, f"decoder.convs.upconv_{i}_1", NUM_CH_DEC[i])
    # dispconv_0: Conv3x3 (reflection pad + conv) to one channel; gain 0.5 keeps the pre-sigmoid
    # spread near 1 so the untrained output is not saturated.
    disp_logit = b.conv(
        b.reflect_pad1(y),
        "decoder.convs.dispconv_0",
        b.he_weight(1, NUM_CH_DEC[0], 3, gain=0.5),
        b.small_bias(1),
    )
    out = b.sigmoid(disp_logit, out="disparity")
    assert b.shapes[out] == (1, 1, HEIGHT_PX, WIDTH_PX), b.shapes[out]
    model = finish(b, "student_r18_untrained", [image_input(3)], [add_graph_output(b, out)],
                   UNTRAINED_DOC)
    return model, b.macs


TINY_DOC = (
    "Tiny test model with the student's contract: input image float32 [1,C,384,640] in [0,1], "
    "output disparity float32 [1,1,384,640] sigmoid. Random weights; for tests only."
)


def build_tiny(channels: int = 3, seed: int = 7) -> tuple[onnx.ModelProto, int]:
    """Same ops as the student (Sub/Div, Conv, Relu, MaxPool, Add, reflect Pad, Elu, nearest
    Resize, Concat, Sigmoid) at a few hundred parameters."""
    b = GraphBuilder(np.random.default_rng(seed + channels))
    b.shapes["image"] = (1, channels, HEIGHT_PX, WIDTH_PX)
    x = b.normalise("image")
    skip = b.relu(b.conv_bn(x, "enc.conv1", "enc.bn1", 4, 3, 2, 1))  # 1/2
    y = b.maxpool(skip)  # 1/4
    branch = b.conv_bn(y, "enc.block.conv", "enc.block.bn", 4, 3, 1, 1, bn_gain=0.5)
    y = b.relu(b.add(branch, y))
    y = b.conv_block(y, "dec.upconv_1_0", 4)
    y = b.upsample2x(y)  # 1/2
    y = b.concat([y, skip])
    y = b.conv_block(y, "dec.upconv_1_1", 4)
    y = b.upsample2x(y)  # 1/1
    disp_logit = b.conv(
        b.reflect_pad1(y), "dec.dispconv_0", b.he_weight(1, 4, 3, gain=1.0), b.small_bias(1)
    )
    out = b.sigmoid(disp_logit, out="disparity")
    assert b.shapes[out] == (1, 1, HEIGHT_PX, WIDTH_PX)
    model = finish(b, f"tiny_student_{channels}ch", [image_input(channels)],
                   [add_graph_output(b, out)], TINY_DOC)
    return model, b.macs


def build_bad_contract(kind: str) -> onnx.ModelProto:
    """Models that each break one clause of the contract, for the runner's load checks."""
    b = GraphBuilder(np.random.default_rng(11))
    doc = f"Contract-violating test model ({kind}); random weights."
    if kind == "wrong-output-shape":
        b.shapes["image"] = (1, 3, HEIGHT_PX, WIDTH_PX)
        y = b.conv(
            "image", "conv", b.he_weight(1, 3, 3), b.small_bias(1), stride=2, pad=1
        )  # [1,1,192,320]
        out = b.sigmoid(y, out="disparity")
        inputs = [image_input(3)]
    elif kind == "wrong-input-rank":
        # image [3,384,640] (no batch axis), output still [1,1,384,640].
        b.shapes["image"] = (3, HEIGHT_PX, WIDTH_PX)
        axes = b.const("axes_0", np.array([0], dtype=np.int64))
        x = b.node("Unsqueeze", ["image", axes], (1, 3, HEIGHT_PX, WIDTH_PX), "unsqueeze")
        y = b.conv(x, "conv", b.he_weight(1, 3, 3), b.small_bias(1), pad=1)
        out = b.sigmoid(y, out="disparity")
        inputs = [helper.make_tensor_value_info(
            "image", TensorProto.FLOAT, [3, HEIGHT_PX, WIDTH_PX])]
    elif kind == "two-inputs":
        b.shapes["image"] = (1, 3, HEIGHT_PX, WIDTH_PX)
        b.shapes["image_previous"] = (1, 3, HEIGHT_PX, WIDTH_PX)
        x = b.add("image", "image_previous")
        y = b.conv(x, "conv", b.he_weight(1, 3, 3), b.small_bias(1), pad=1)
        out = b.sigmoid(y, out="disparity")
        inputs = [image_input(3), helper.make_tensor_value_info(
            "image_previous", TensorProto.FLOAT, [1, 3, HEIGHT_PX, WIDTH_PX])]
    elif kind == "int-input":
        # image uint8 [1,3,384,640]: raw pixels instead of float32 in [0,1].
        b.shapes["image"] = (1, 3, HEIGHT_PX, WIDTH_PX)
        x = b.node("Cast", ["image"], b.shapes["image"], "cast", to=TensorProto.FLOAT)
        y = b.conv(x, "conv", b.he_weight(1, 3, 3), b.small_bias(1), pad=1)
        out = b.sigmoid(y, out="disparity")
        inputs = [helper.make_tensor_value_info(
            "image", TensorProto.UINT8, [1, 3, HEIGHT_PX, WIDTH_PX])]
    else:
        raise ValueError(kind)
    return finish(b, kind.replace("-", "_"), inputs, [add_graph_output(b, out)], doc)


BAD_CONTRACT_KINDS = ["wrong-output-shape", "wrong-input-rank", "two-inputs", "int-input"]


def save(model: onnx.ModelProto, path: pathlib.Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = model.SerializeToString(deterministic=True)
    path.write_bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    print(f"wrote {path} ({len(data)} bytes, sha256 {digest})")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=pathlib.Path, help="where to write the model")
    parser.add_argument("--tiny", action="store_true", help="write the tiny test model")
    parser.add_argument("--channels", type=int, default=3, choices=[1, 3],
                        help="input channels of the tiny model")
    parser.add_argument("--fixtures", type=pathlib.Path,
                        help="write every tiny and bad-contract fixture into this folder")
    args = parser.parse_args(argv)

    if args.fixtures is not None:
        for channels, name in [(3, "tiny-student.onnx"), (1, "tiny-student-1ch.onnx")]:
            model, macs = build_tiny(channels)
            save(model, args.fixtures / name)
            print(f"  {macs} MAC")
        for kind in BAD_CONTRACT_KINDS:
            save(build_bad_contract(kind), args.fixtures / f"{kind}.onnx")
        return 0
    if args.out is None:
        parser.error("--out or --fixtures is required")
    if args.tiny:
        model, macs = build_tiny(args.channels)
    else:
        model, macs = build_student()
    save(model, args.out)
    params = sum(int(np.prod(t.dims)) for t in model.graph.initializer)
    print(f"parameters: {params}")
    print(f"MAC (sum over Conv of out_h*out_w*out_c*in_c*kh*kw): {macs} = {macs / 1e9:.3f} GMAC")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
