"""Export a trained student to ONNX with the runner's contract (models/README.md).

  python -m fisheye_distill.export runs/full/student.pt --out models/student-r18-320x192.onnx

The graph is written with models/make_student.py's GraphBuilder, node for node the graph of the
untrained student (same operators, opset, initialiser names, input `image` float32
[1,3,384,640] in [0,1] with (x - 0.45) / 0.225 inside, output `disparity` = sigmoid at scale 0),
with the trained weights and BatchNorm folded into the convolutions. This needs no ONNX exporter
in torch, and the contract cannot drift from the one the tests and goldens already pin.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import pathlib
import sys

import numpy as np
import onnx
import torch

from .data import read_sensor_yaml
from .networks import DepthStudent, channels

# The metadata key of the camera a student was trained on (crates/fisheye-depth/src/infer/lens.rs).
TRAINING_CAMERA_KEY = "training_camera"

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
HEIGHT_PX = 384
WIDTH_PX = 640


def _make_student_module():
    path = REPO_ROOT / "models" / "make_student.py"
    spec = importlib.util.spec_from_file_location("make_student", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def _folded(conv: torch.nn.Conv2d, bn: torch.nn.BatchNorm2d) -> tuple[np.ndarray, np.ndarray]:
    weight = conv.weight.detach().double().numpy()
    scale = (bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)).numpy()
    bias = bn.bias.detach().double().numpy() - bn.running_mean.double().numpy() * scale
    return (weight * scale[:, None, None, None]).astype(np.float32), bias.astype(np.float32)


def build_onnx(student: DepthStudent, doc: str, height_px: int = HEIGHT_PX,
               width_px: int = WIDTH_PX) -> onnx.ModelProto:
    ms = _make_student_module()
    b = ms.GraphBuilder(np.random.default_rng(0))
    b.shapes["image"] = (1, 3, height_px, width_px)
    x = b.normalise("image")
    net = student.encoder.encoder

    def conv_bn(x: str, name: str, conv, bn, stride: int, pad: int) -> str:
        w, bias = _folded(conv, bn)
        return b.conv(x, name, w, bias, stride=stride, pad=pad)

    features = [b.relu(conv_bn(x, "encoder.encoder.conv1", net.conv1, net.bn1, 2, 3))]
    y = b.maxpool(features[0])
    for layer_index, layer in enumerate((net.layer1, net.layer2, net.layer3, net.layer4), 1):
        for block_index, block in enumerate(layer):
            prefix = f"encoder.encoder.layer{layer_index}.{block_index}"
            stride = block.conv1.stride[0]
            branch = b.relu(conv_bn(y, f"{prefix}.conv1", block.conv1, block.bn1, stride, 1))
            branch = conv_bn(branch, f"{prefix}.conv2", block.conv2, block.bn2, 1, 1)
            if block.downsample is not None:
                shortcut = conv_bn(y, f"{prefix}.downsample.0", block.downsample[0],
                                   block.downsample[1], stride, 0)
            else:
                shortcut = y
            y = b.relu(b.add(branch, shortcut))
        features.append(y)
    enc_channels, dec_channels = channels(student.width)
    for feat, c in zip(features, enc_channels):
        assert b.shapes[feat][1] == c

    convs = student.decoder.convs

    def conv_block(x: str, key: str) -> str:
        conv = convs[key].conv
        y = b.conv(b.reflect_pad1(x), f"decoder.convs.{key}",
                   conv.weight.detach().numpy(), conv.bias.detach().numpy())
        return b.elu(y)

    y = features[-1]
    for i in range(4, -1, -1):
        y = conv_block(y, f"upconv_{i}_0")
        y = b.upsample2x(y)
        if i > 0:
            y = b.concat([y, features[i - 1]])
        y = conv_block(y, f"upconv_{i}_1")
    disp = convs["dispconv_0"].conv
    logit = b.conv(b.reflect_pad1(y), "decoder.convs.dispconv_0",
                   disp.weight.detach().numpy(), disp.bias.detach().numpy())
    out = b.sigmoid(logit, out="disparity")
    assert dec_channels[0] == disp.weight.shape[1]
    image = onnx.helper.make_tensor_value_info(
        "image", onnx.TensorProto.FLOAT, [1, 3, height_px, width_px])
    return ms.finish(b, graph_name(student.width), [image], [ms.add_graph_output(b, out)], doc)


def graph_name(width: float) -> str:
    """student_r18 at full width, student_r18w50 at half width."""
    return "student_r18" if width == 1.0 else f"student_r18w{round(width * 100)}"


def _store_weights(model: onnx.ModelProto, encode) -> onnx.ModelProto:
    """Replaces each initialiser `encode(init, array)` returns something for by its stored
    tensors, and puts the nodes that turn them back into the float32 `<name>` at the start of
    the graph; `encode` returns None for an initialiser kept as it is."""
    graph = model.graph
    decoders, kept = [], []
    for init in graph.initializer:
        encoded = encode(init, onnx.numpy_helper.to_array(init))
        if encoded is None:
            kept.append(init)
            continue
        stored, nodes = encoded
        kept.extend(stored)
        decoders.extend(nodes)
    del graph.initializer[:]
    graph.initializer.extend(kept)
    nodes = decoders + list(graph.node)
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model, full_check=True)
    return model


def store_weights_fp16(model: onnx.ModelProto, min_elements: int = 1024) -> onnx.ModelProto:
    """Stores every large float32 initialiser as float16 with a Cast back to float32 at the
    start of the graph: half the file, the same float32 arithmetic in every runtime (the
    runtimes fold the casts at load). The weights are rounded to float16 once, here."""

    def encode(init, array):
        if init.data_type != onnx.TensorProto.FLOAT or array.size < min_elements:
            return None
        half = onnx.numpy_helper.from_array(array.astype(np.float16), f"{init.name}.fp16")
        return [half], [onnx.helper.make_node("Cast", [half.name], [init.name],
                                              name=f"{init.name}.cast", to=onnx.TensorProto.FLOAT)]

    return _store_weights(model, encode)


def store_weights_int8(model: onnx.ModelProto) -> onnx.ModelProto:
    """Stores every convolution weight as int8 with one float32 scale per output channel
    (symmetric, scale = max |w| / 127): `<name>.int8` and `<name>.scale`, turned back into the
    float32 `<name>` by Cast and Mul at the start of the graph. A quarter of the float32 file;
    every runtime folds the two nodes into float32 weights at load, so the arithmetic stays
    float32 (this is storage, not models/quantize.py's int8 inference). Biases and tensors
    under 1024 values stay float32."""
    weights = {n.input[1] for n in model.graph.node if n.op_type == "Conv"}

    def encode(init, array):
        if (init.name not in weights or init.data_type != onnx.TensorProto.FLOAT
                or array.ndim != 4 or array.size < 1024):
            return None
        peak = np.abs(array).reshape(array.shape[0], -1).max(axis=1)
        scale = np.where(peak > 0, peak / 127.0, 1.0).astype(np.float32)
        q = np.clip(np.rint(array / scale[:, None, None, None]), -127, 127).astype(np.int8)
        name = init.name
        return ([onnx.numpy_helper.from_array(q, f"{name}.int8"),
                 onnx.numpy_helper.from_array(scale.reshape(-1, 1, 1, 1), f"{name}.scale")],
                [onnx.helper.make_node("Cast", [f"{name}.int8"], [f"{name}.float"],
                                       name=f"{name}.cast", to=onnx.TensorProto.FLOAT),
                 onnx.helper.make_node("Mul", [f"{name}.float", f"{name}.scale"], [name],
                                       name=f"{name}.dequantize")])

    return _store_weights(model, encode)


def load_student(checkpoint: pathlib.Path) -> DepthStudent:
    """A checkpoint's depth network; `width` (absent: 1.0) says how wide it was built."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    student = DepthStudent(float(state.get("width", 1.0)))
    student.load_state_dict(state["depth"])
    student.eval()
    return student


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", type=pathlib.Path)
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--width", type=int,
                   help=f"network input width (default: --trained-at's, else {WIDTH_PX})")
    p.add_argument("--height", type=int,
                   help=f"network input height (default: --trained-at's, else {HEIGHT_PX})")
    p.add_argument("--trained-at", help="WxH the weights were trained at (into the doc string)")
    storage = p.add_mutually_exclusive_group()
    storage.add_argument("--fp16-weights", action="store_true",
                         help="store the weights as float16, cast to float32 inside the graph")
    storage.add_argument("--int8-weights", action="store_true",
                         help="store the conv weights as int8 per output channel, dequantized "
                         "to float32 inside the graph (store_weights_int8)")
    p.add_argument("--doc", help="doc string (default: the contract, the sizes)")
    p.add_argument("--training-camera", type=pathlib.Path, metavar="SENSOR_YAML",
                   help="the sensor.yaml of the frames the student was trained on, recorded as "
                   "`training_camera` metadata (the service resamples other lenses into it)")
    a = p.parse_args(argv)
    trained = None
    if a.trained_at:
        w, sep, h = a.trained_at.partition("x")
        if not (sep and w.isdigit() and h.isdigit() and int(w) > 0 and int(h) > 0):
            p.error(f"--trained-at {a.trained_at!r}: expected WxH, e.g. 320x192")
        trained = (int(w), int(h))
    # A student runs at the size it was trained at unless asked otherwise: the same weights at
    # another size lose most of their quality (models/README.md, "Why the size matters").
    a.width = a.width or (trained[0] if trained else WIDTH_PX)
    a.height = a.height or (trained[1] if trained else HEIGHT_PX)
    if trained and trained != (a.width, a.height):
        print(f"warning: exporting weights trained at {a.trained_at} for a {a.width}x{a.height} "
              "input; depth is worse at another size than the training one", file=sys.stderr)
    size = f"{a.width}x{a.height}"
    student = load_student(a.checkpoint)
    architecture = ("ResNet18" if student.width == 1.0
                    else f"ResNet18 at {student.width:g} of its width")
    doc = a.doc or (
        f"Monodepth2-style {architecture} depth student trained with the FisheyeDistill losses"
        f"{f' at {a.trained_at}' if a.trained_at else ''}. Input image float32 "
        f"[1,3,{a.height},{a.width}] ({size}) in [0,1], normalised inside as (x-0.45)/0.225. "
        f"Output disparity float32 [1,1,{a.height},{a.width}], sigmoid s; "
        "depth = 1/(9.99*s + 0.01), z-depth.")
    model = build_onnx(student, doc, height_px=a.height, width_px=a.width)
    props = {}
    if a.trained_at:
        # The service warns when a config runs the model at another size
        # (crates/fisheye-depth/src/infer/contract.rs).
        props["trained_size"] = a.trained_at
    if a.training_camera:
        camera, _ = read_sensor_yaml(a.training_camera)
        props[TRAINING_CAMERA_KEY] = camera.training_camera_json()
    else:
        print("warning: no --training-camera: the service cannot resample other lenses into "
              "this student's", file=sys.stderr)
    if props:
        onnx.helper.set_model_props(model, props)
    if a.fp16_weights:
        model = store_weights_fp16(model)
    if a.int8_weights:
        model = store_weights_int8(model)
    data = model.SerializeToString(deterministic=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_bytes(data)
    print(f"wrote {a.out} ({len(data)} bytes, sha256 {hashlib.sha256(data).hexdigest()})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
