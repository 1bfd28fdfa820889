#!/usr/bin/env python3
"""Static int8 quantization of a depth student (QDQ, per-channel), calibrated on synthetic frames.

    python models/quantize.py --model models/student-r18-320x192.onnx \
        --out models/student-r18-320x192.int8.onnx --frames CAL/normal CAL/low-light ...

Each `--frames` item is a `fisheye-depth synth` output folder (its `mav0/cam*/data/*.png` are
read and its `dataset.toml` names the condition), a folder of 8-bit PNGs, or one PNG. Instead of
`--frames`, `--synth BINARY` renders the calibration set itself: `--frames-per-condition` frames of
each of the four conditions (normal, low-light, over-exposed, textureless) with fixed seeds.

Steps, all deterministic (the same inputs give the same bytes; the sha256 is printed):
1. float16 weights stored as initialisers behind `Cast(to=float)` nodes, and int8-stored weights
   (`Cast` then `Mul` by their per-channel scale: fisheye_distill.export's `--int8-weights`) are
   folded into float32 initialisers (the quantizer calibrates and quantizes float32 weights only);
2. the gray input folded (`fold_gray_input`, unless `--keep-channels`): a student that takes the
   gray frame replicated to 3 channels, normalised by scalars before its first Conv, takes it
   once ([1,1,H,W]) with that Conv's weights summed over the channels, so the service writes a
   third of the input and the first Conv does a third of its work;
3. onnxruntime's `quant_pre_process` (shape inference, graph optimisation: BatchNorm/constant
   folding);
4. `quantize_static`: QDQ format, int8 weights per output channel, uint8 activations (asymmetric),
   MinMax calibration over the frames in sorted order.

Frames are fed as the service feeds them: gray 8-bit, resized (bilinear, half-pixel centres) to
the model's own input size (read from the model, so 640x384, 320x192 and 160x96 students all
work), scaled to [0,1], replicated to 3 channels when the model takes 3.

The int8 file records what it was made from in its metadata: `source_sha256` (the sha256 of the
fp32 file's bytes) and `quantize_recipe` (the options that shape the result). The service refuses
an int8 file whose `source_sha256` is not its fp32 model's (a stale quantization after a model
update). `--if-stale` skips the work when `--out` already records the same model and recipe: the
set-up (scripts/setup.sh) runs it on every start and derives each file once.

Only the OpenVINO backend gains from the result on CPUs without VNNI (models/README.md).
"""

from __future__ import annotations

import argparse
import hashlib
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, numpy_helper

CONDITIONS = ("normal", "low-light", "over-exposed", "textureless")


def input_signature(model: onnx.ModelProto) -> tuple[str, int, int, int]:
    """The model's single input: name, channels, height, width (fixed dimensions required)."""
    weights = {t.name for t in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in weights]
    if len(inputs) != 1:
        raise SystemExit(f"the model has {len(inputs)} inputs, expected exactly one")
    dims = [d.dim_value if d.HasField("dim_value") else 0 for d in inputs[0].type.tensor_type.shape.dim]
    if len(dims) != 4 or dims[1] not in (1, 3) or dims[2] <= 0 or dims[3] <= 0:
        raise SystemExit(
            f"input `{inputs[0].name}` has shape {dims}, expected fixed [1,3,H,W] or [1,1,H,W]"
        )
    return inputs[0].name, dims[1], dims[2], dims[3]


def fold_float16_casts(model: onnx.ModelProto) -> int:
    """Replaces every Cast(to=float) of an initialiser by a float32 initialiser; returns the count."""
    graph = model.graph
    initializers = {t.name: t for t in graph.initializer}
    consumers: dict[str, int] = {}
    for node in graph.node:
        for name in node.input:
            consumers[name] = consumers.get(name, 0) + 1
    outputs = {o.name for o in graph.output}
    folded = []
    for node in graph.node:
        if node.op_type != "Cast" or len(node.input) != 1 or node.input[0] not in initializers:
            continue
        to = next((a.i for a in node.attribute if a.name == "to"), None)
        if to != TensorProto.FLOAT or node.output[0] in outputs:
            continue
        source = initializers[node.input[0]]
        value = numpy_helper.to_array(source).astype(np.float32)
        graph.initializer.append(numpy_helper.from_array(value, node.output[0]))
        consumers[source.name] -= 1
        if consumers[source.name] == 0:
            graph.initializer.remove(source)
            del initializers[source.name]
        folded.append(node)
    for node in folded:
        graph.node.remove(node)
    return len(folded)


def fold_constant_muls(model: onnx.ModelProto) -> int:
    """Replaces every Mul of two float32 initialisers (an int8-stored weight times its scale,
    after `fold_float16_casts` turned the int8 into float32) by their product; returns the count."""
    graph = model.graph
    initializers = {t.name: t for t in graph.initializer}
    outputs = {o.name for o in graph.output}
    folded = []
    for node in graph.node:
        if (node.op_type != "Mul" or len(node.input) != 2 or node.output[0] in outputs
                or not all(name in initializers for name in node.input)):
            continue
        a, b = (numpy_helper.to_array(initializers[name]) for name in node.input)
        if a.dtype != np.float32 or b.dtype != np.float32:
            continue
        product = numpy_helper.from_array((a * b).astype(np.float32), node.output[0])
        graph.initializer.append(product)
        initializers[product.name] = product
        folded.append(node)
    for node in folded:
        graph.node.remove(node)
    used = {name for node in graph.node for name in node.input} | outputs
    for name in [n for n in initializers if n not in used]:
        graph.initializer.remove(initializers[name])
    return len(folded)


def fold_gray_input(model: onnx.ModelProto) -> bool:
    """Makes a model that takes the gray frame replicated to 3 channels take it once, [1,1,H,W]:
    where the input reaches the first Conv only through elementwise Sub/Div/Mul/Add by scalar
    initialisers (the student's normalisation), those ops commute with the replication, and the
    Conv of three equal channels is the Conv of one with its weights summed over the channels
    (exact up to float summation order). Returns whether the model was folded; a model of
    another shape is left as it is."""
    graph = model.graph
    initializers = {t.name: t for t in graph.initializer}
    inputs = [i for i in graph.input if i.name not in initializers]
    if len(inputs) != 1:
        return False
    dims = inputs[0].type.tensor_type.shape.dim
    if len(dims) != 4 or dims[1].dim_value != 3:
        return False
    consumers: dict[str, list] = {}
    for node in graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    tensor, chain = inputs[0].name, []
    while True:
        users = consumers.get(tensor, [])
        if len(users) != 1:
            return False
        node = users[0]
        if node.op_type == "Conv":
            break
        others = [name for name in node.input if name != tensor]
        scalar = (
            len(node.input) == 2 and node.input[0] == tensor and len(others) == 1
            and others[0] in initializers
            and numpy_helper.to_array(initializers[others[0]]).size == 1
        )
        if node.op_type not in ("Sub", "Div", "Mul", "Add") or not scalar:
            return False
        chain.append(node)
        tensor = node.output[0]
    conv = node
    group = next((a.i for a in conv.attribute if a.name == "group"), 1)
    weight_name = conv.input[1] if len(conv.input) > 1 else ""
    if conv.input[0] != tensor or group != 1 or weight_name not in initializers:
        return False
    if len(consumers.get(weight_name, [])) != 1:
        return False
    weight = numpy_helper.to_array(initializers[weight_name])
    if weight.ndim != 4 or weight.shape[1] != 3:
        return False
    summed = weight.astype(np.float32).sum(axis=1, keepdims=True, dtype=np.float32)
    graph.initializer.remove(initializers[weight_name])
    graph.initializer.append(numpy_helper.from_array(summed, weight_name))
    dims[1].dim_value = 1
    # The shapes recorded for the chain's tensors held 3 channels; shape inference redoes them.
    stale = {n.output[0] for n in chain}
    for info in [v for v in graph.value_info if v.name in stale]:
        graph.value_info.remove(info)
    return True


def condition_of(folder: Path) -> str | None:
    dataset = folder / "dataset.toml"
    if not dataset.is_file():
        return None
    match = re.search(r'^condition\s*=\s*"([^"]+)"', dataset.read_text(), re.MULTILINE)
    return match.group(1) if match else None


def frame_files(item: Path) -> list[Path]:
    if item.is_file():
        return [item]
    if not item.is_dir():
        raise SystemExit(f"{item}: no such folder or file (expected a `fisheye-depth synth` output)")
    if (item / "mav0").is_dir():
        files = sorted(item.glob("mav0/cam*/data/*.png"))
    else:
        files = sorted(item.glob("*.png"))
    if not files:
        raise SystemExit(f"{item}: no frames (expected mav0/cam*/data/*.png or *.png)")
    return files


def load_frame(path: Path, channels: int, height: int, width: int) -> np.ndarray:
    import cv2  # opencv-python-headless (scripts/requirements.txt)

    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise SystemExit(f"{path}: not a readable image")
    if gray.shape != (height, width):
        gray = cv2.resize(gray, (width, height), interpolation=cv2.INTER_LINEAR)
    x = gray.astype(np.float32) / np.float32(255.0)
    return np.ascontiguousarray(np.broadcast_to(x, (1, channels, height, width)), dtype=np.float32)


def synthesize(binary: str, out: Path, frames: int, seed: int) -> list[Path]:
    """Renders `frames` frames of every condition with `fisheye-depth synth`; returns the folders."""
    folders = []
    for index, condition in enumerate(CONDITIONS):
        folder = out / condition
        subprocess.run(
            [binary, "synth", "--out", str(folder), "--frames", str(frames),
             "--seed", str(seed + index), "--condition", condition],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        folders.append(folder)
    return folders


def float_nodes(model, keep: str) -> list[str]:
    """The nodes that stay float32: with `ends`, the first Conv (it sees the raw image) and the
    output head (the last Conv and what follows it: the sigmoid), where int8 rounding costs the
    most depth accuracy for the least time (together ~3 % of the student's MACs)."""
    if keep == "none":
        return []
    nodes = list(model.graph.node)
    convs = [i for i, n in enumerate(nodes) if n.op_type == "Conv"]
    if not convs:
        return []
    head = [n.name for n in nodes[convs[-1]:]]
    return [nodes[convs[0]].name] + head


SOURCE_KEY = "source_sha256"
RECIPE_KEY = "quantize_recipe"


def recorded(path: Path) -> dict[str, str]:
    """The metadata an int8 file records (empty when it cannot be read)."""
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception:  # a truncated or foreign file is simply stale
        return {}
    return {p.key: p.value for p in model.metadata_props}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, required=True, help="the fp32 ONNX student")
    parser.add_argument("--out", type=Path, required=True, help="the int8 QDQ model to write")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--frames", type=Path, nargs="+", help="synth folders, PNG folders or PNGs")
    source.add_argument("--synth", metavar="BINARY", help="render the frames with `BINARY synth`")
    parser.add_argument("--frames-per-condition", type=int, default=4, help="with --synth (4)")
    parser.add_argument("--seed", type=int, default=1000, help="with --synth: first seed (1000)")
    parser.add_argument(
        "--keep-float",
        choices=["ends", "none"],
        default="ends",
        help="ends (default): the first conv and the output head (the last conv and the sigmoid) "
        "stay float32; none: quantize every conv",
    )
    parser.add_argument(
        "--method",
        choices=["minmax", "percentile", "entropy"],
        default="minmax",
        help="activation calibration (minmax)",
    )
    parser.add_argument(
        "--any-conditions",
        action="store_true",
        help="accept a calibration set that lacks some of the four conditions",
    )
    parser.add_argument(
        "--keep-channels",
        action="store_true",
        help="keep a 3-channel input as it is (by default a student that takes the gray frame "
        "replicated to 3 channels is folded to take it once, [1,1,H,W])",
    )
    parser.add_argument(
        "--if-stale",
        action="store_true",
        help="do nothing when --out already records this model's sha256 and the same recipe",
    )
    parser.add_argument(
        "--expect-sha256",
        help="the sha256 the result had where it was measured: a different result is reported "
        "(the calibration's float arithmetic may differ between CPUs), not refused",
    )
    args = parser.parse_args(argv)
    if not args.model.is_file():
        raise SystemExit(f"{args.model}: no such model file")
    source_sha256 = hashlib.sha256(args.model.read_bytes()).hexdigest()
    if args.frames:
        frame_list = sorted(str(f) for item in args.frames for f in frame_files(item))
        frames_sha = hashlib.sha256()
        for f in frame_list:
            frames_sha.update(Path(f).read_bytes())
        frames_id = f"frames {len(frame_list)} sha256 {frames_sha.hexdigest()[:16]}"
    else:
        frames_id = f"synth {args.frames_per_condition} per condition from seed {args.seed}"
    recipe = f"qdq per-channel u8/s8 {args.method}, float {args.keep_float}, {frames_id}"
    if not args.keep_channels:
        recipe += ", gray input folded"
    if args.if_stale and args.out.is_file():
        have = recorded(args.out)
        if have.get(SOURCE_KEY) == source_sha256 and have.get(RECIPE_KEY) == recipe:
            print(f"{args.out}: up to date (made from {args.model}, sha256 {source_sha256[:16]}...)")
            return 0

    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    model = onnx.load(str(args.model))
    folded = fold_float16_casts(model)
    scales = fold_constant_muls(model)
    gray_folded = not args.keep_channels and fold_gray_input(model)
    name, channels, height, width = input_signature(model)

    with tempfile.TemporaryDirectory(prefix="fisheye-depth-quantize-") as tmp:
        tmp = Path(tmp)
        items = args.frames or synthesize(args.synth, tmp / "frames", args.frames_per_condition, args.seed)
        files: list[Path] = []
        conditions = set()
        for item in items:
            files += frame_files(item)
            if item.is_dir() and (condition := condition_of(item)):
                conditions.add(condition)
        missing = [c for c in CONDITIONS if c not in conditions]
        if missing and not args.any_conditions:
            raise SystemExit(
                f"the calibration frames lack the condition(s) {', '.join(missing)} (found "
                f"{sorted(conditions) or 'none'} in the folders' dataset.toml): calibrate on all four "
                "(`fisheye-depth synth --condition C`), or pass --any-conditions"
            )
        frames = [load_frame(f, channels, height, width) for f in files]

        class Frames(CalibrationDataReader):
            def __init__(self) -> None:
                self.items = iter(frames)

            def get_next(self):
                frame = next(self.items, None)
                return None if frame is None else {name: frame}

        folded_path = tmp / "folded.onnx"
        onnx.save(model, str(folded_path))
        del model
        prepared = tmp / "prepared.onnx"
        quant_pre_process(str(folded_path), str(prepared), skip_symbolic_shape=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        excluded = float_nodes(onnx.load(str(prepared)), args.keep_float)
        method = {
            "minmax": CalibrationMethod.MinMax,
            "percentile": CalibrationMethod.Percentile,
            "entropy": CalibrationMethod.Entropy,
        }[args.method]
        quantize_static(
            str(prepared),
            str(args.out),
            Frames(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=method,
            nodes_to_exclude=excluded,
            extra_options={"CalibPercentile": 99.999} if args.method == "percentile" else {},
            # Not `CalibMaxIntermediateOutputs`: onnxruntime 1.31 drops the collected outputs
            # without reducing them when that count is reached, so only the last frames count.
        )
    quantized = onnx.load(str(args.out))
    props = {p.key: p.value for p in quantized.metadata_props}
    props.update({SOURCE_KEY: source_sha256, RECIPE_KEY: recipe})
    onnx.helper.set_model_props(quantized, props)
    partial = args.out.with_suffix(".partial")
    partial.write_bytes(quantized.SerializeToString(deterministic=True))
    partial.replace(args.out)
    digest = hashlib.sha256(args.out.read_bytes()).hexdigest()
    print(
        f"{args.out}: int8 QDQ per-channel, input {channels}x{height}x{width}, {args.method} "
        f"calibration, {len(excluded)} node(s) kept float ({', '.join(excluded) or 'none'}), "
        f"{len(files)} calibration frames ({', '.join(sorted(conditions)) or 'no condition named'}), "
        f"{folded} casts folded, {scales} scales folded, "
        f"{'gray input folded to 1 channel, ' if gray_folded else ''}"
        f"{args.out.stat().st_size} bytes, sha256 {digest}"
    )
    if args.expect_sha256 and args.expect_sha256 != digest:
        print(
            f"note: {args.out} differs from the file measured in models/README.md (sha256 "
            f"{args.expect_sha256}); this CPU's calibration arithmetic rounds differently. "
            "It is still this model's quantization; check its accuracy with "
            "training/scripts/eval_service.sh if it matters.",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
