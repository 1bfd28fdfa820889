#!/usr/bin/env python3
"""Generate a tiny stand-in with the signature of the public MiDaS / DPT ONNX exports, for tests.

It is NOT a depth network: two seeded 3x3 convolutions and a softplus, a few hundred weights,
so that `fisheye-depth teach` and its checks can run without the real teacher weights (hundreds
of megabytes, not fetchable here). What it shares with MiDaS v2.1 / DPT exports is the contract
`fisheye-depth teach` checks at load (training/README.md, "The teacher"):

  input  `0`    float32 [1,3,H,W], RGB normalised (x - mean) / std
  output `797`  float32 [1,H,W] (MiDaS v2.1's export; `--output-rank 4`: [1,1,H,W]),
                positive, read as relative inverse depth

The graph mixes the three channels with different weights, so a mistake in the per-channel
normalisation or the channel order shows in the output. Only `onnx` and numpy are used; the same
command writes the same bytes.

  python models/make_teacher_fixture.py --out /tmp/teacher-fixture.onnx
  python models/make_teacher_fixture.py --out /tmp/t.onnx --width 384 --height 384 --output-rank 4
  python models/make_teacher_fixture.py --out /tmp/t.onnx --dynamic     # symbolic N, H, W
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 13


def build(width: int, height: int, output_rank: int, dynamic: bool, seed: int) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)
    hidden = 4
    w1 = (rng.standard_normal((hidden, 3, 3, 3)) * 0.4).astype(np.float32)
    # Each input channel weighted differently: R, G and B are not interchangeable.
    w1 *= np.array([1.0, -0.6, 0.3], dtype=np.float32)[None, :, None, None]
    b1 = (rng.standard_normal(hidden) * 0.1).astype(np.float32)
    w2 = (rng.standard_normal((1, hidden, 3, 3)) * 0.4).astype(np.float32)
    b2 = np.array([0.5], dtype=np.float32)
    initializers = [
        numpy_helper.from_array(w1, "conv1.weight"),
        numpy_helper.from_array(b1, "conv1.bias"),
        numpy_helper.from_array(w2, "conv2.weight"),
        numpy_helper.from_array(b2, "conv2.bias"),
        numpy_helper.from_array(np.array([1], dtype=np.int64), "squeeze.axes"),
    ]
    nodes = [
        helper.make_node("Conv", ["0", "conv1.weight", "conv1.bias"], ["h1"],
                         kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
        helper.make_node("Tanh", ["h1"], ["a1"]),
        helper.make_node("Conv", ["a1", "conv2.weight", "conv2.bias"], ["h2"],
                         kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
        helper.make_node("Softplus", ["h2"], ["inverse_depth" if output_rank == 4 else "s"]),
    ]
    if output_rank == 3:
        nodes.append(helper.make_node("Squeeze", ["s", "squeeze.axes"], ["797"]))
    else:
        nodes[-1].output[0] = "797"
    n, h, w = ("batch", "height", "width") if dynamic else (1, height, width)
    out_shape = [n, h, w] if output_rank == 3 else [n, 1, h, w]
    graph = helper.make_graph(
        nodes,
        "teacher_fixture",
        [helper.make_tensor_value_info("0", TensorProto.FLOAT, [n, 3, h, w])],
        [helper.make_tensor_value_info("797", TensorProto.FLOAT, out_shape)],
        initializer=initializers,
        doc_string="Tiny MiDaS-signature fixture for fisheye-depth teach tests; not a depth network.",
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="fisheye-depth make_teacher_fixture.py")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--height", type=int, default=96)
    parser.add_argument("--output-rank", type=int, choices=(3, 4), default=3)
    parser.add_argument("--dynamic", action="store_true", help="symbolic batch, height and width")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model = build(args.width, args.height, args.output_rank, args.dynamic, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, args.out)
    print(f"{args.out}: {args.out.stat().st_size} bytes")


if __name__ == "__main__":
    main()
