"""Re-declare a fully convolutional student at another input size (same weights, same graph).

  python models/resize_student.py IN.onnx --width 160 --height 96 --out OUT.onnx

The student's only size-dependent parts are the input and output shapes (Resize uses scales), so
the declared shapes are rewritten and the intermediate shapes inferred again. The file keeps its
`trained_size` metadata, so the service warns when the new size is not the one it was trained at.
"""

from __future__ import annotations

import argparse
import hashlib
import pathlib
import sys

import onnx


def resized(model: onnx.ModelProto, width: int, height: int) -> onnx.ModelProto:
    if width % 32 or height % 32:
        raise ValueError(f"the student needs sizes divisible by 32 (five stride-2 stages), got {width}x{height}")
    graph = model.graph
    for value in list(graph.input) + list(graph.output):
        dims = value.type.tensor_type.shape.dim
        if len(dims) != 4:
            raise ValueError(f"`{value.name}` has rank {len(dims)}, expected 4 (NCHW)")
        dims[2].dim_value, dims[3].dim_value = height, width
    del graph.value_info[:]
    model = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    onnx.checker.check_model(model, full_check=True)
    return model


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", type=pathlib.Path)
    p.add_argument("--width", type=int, required=True)
    p.add_argument("--height", type=int, required=True)
    p.add_argument("--out", type=pathlib.Path, required=True)
    a = p.parse_args(argv)
    try:
        model = resized(onnx.load(a.model), a.width, a.height)
    except ValueError as error:
        print(f"{a.model}: {error}", file=sys.stderr)
        return 2
    data = model.SerializeToString(deterministic=True)
    a.out.write_bytes(data)
    print(f"wrote {a.out} ({len(data)} bytes, sha256 {hashlib.sha256(data).hexdigest()})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
