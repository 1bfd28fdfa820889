#!/usr/bin/env python3
"""Golden inputs and outputs for the ONNX models, from onnxruntime (CPUExecutionProvider).

Writes into tests/golden/models/:
  input-random-gray.npy     float32 [1,1,384,640], seeded random 8-bit levels (k/255)
  input-gradient-gray.npy   float32 [1,1,384,640], smooth gradient with soft ripples, 8-bit levels
  <case>-output.npy         float32 [1,1,384,640], the model's `disparity`
  golden.json               model sha256s, onnxruntime version, names, shapes, output stats

The inputs are stored with one channel to keep the committed files small: a 3-channel model is
fed the frame replicated to 3 channels (np.repeat, exact), as the service does with gray frames.
The full student (models/student-r18-untrained.onnx) is not committed; regenerate it with
`python models/make_student.py --out models/student-r18-untrained.onnx` (same bytes every time;
golden.json holds its sha256), and a test that cannot find it should skip.

  python tests/golden/make_model_golden.py
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys

import numpy as np
import onnx
import onnxruntime as ort

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT_DIR = ROOT / "tests" / "golden" / "models"
HEIGHT_PX = 384
WIDTH_PX = 640

# (case name, model path relative to the root, input name, committed?)
CASES = [
    ("tiny-student-random", "tests/fixtures/models/tiny-student.onnx", "random", True),
    ("tiny-student-1ch-gradient", "tests/fixtures/models/tiny-student-1ch.onnx", "gradient", True),
    ("student-r18-untrained-random", "models/student-r18-untrained.onnx", "random", False),
]


def random_gray() -> np.ndarray:
    levels = np.random.default_rng(20240613).integers(0, 256, (HEIGHT_PX, WIDTH_PX))
    return (levels.astype(np.float32) / np.float32(255.0))[None, None]


def gradient_gray() -> np.ndarray:
    y, x = np.mgrid[0:HEIGHT_PX, 0:WIDTH_PX].astype(np.float64)
    ramp = 0.6 * x / (WIDTH_PX - 1) + 0.3 * y / (HEIGHT_PX - 1)
    ripple = 0.05 * np.sin(2 * np.pi * x / 160.0) * np.cos(2 * np.pi * y / 96.0)
    levels = np.clip(np.rint(255.0 * (ramp + ripple + 0.05)), 0, 255)
    return (levels.astype(np.float32) / np.float32(255.0))[None, None]


INPUTS = {
    "random": ("input-random-gray.npy", random_gray,
               "seeded (PCG64 20240613) uniform 8-bit levels k/255"),
    "gradient": ("input-gradient-gray.npy", gradient_gray,
                 "0.6*x/639 + 0.3*y/383 + 0.05 + 0.05*sin(2pi x/160)*cos(2pi y/96), "
                 "quantised to k/255"),
}


def sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def dims(value_info: onnx.ValueInfoProto) -> list[int]:
    return [d.dim_value for d in value_info.type.tensor_type.shape.dim]


def main() -> int:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    frames = {}
    inputs_json = {}
    for key, (file_name, make, description) in INPUTS.items():
        frame = make()
        np.save(OUT_DIR / file_name, frame)
        frames[key] = frame
        inputs_json[key] = {
            "file": file_name,
            "dtype": "float32",
            "shape": list(frame.shape),
            "description": description,
        }

    options = ort.SessionOptions()
    # One thread: the reduction order, and so the last bits, do not depend on the core count.
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    cases_json = []
    for case, model_rel, input_key, committed in CASES:
        model_path = ROOT / model_rel
        if not model_path.exists():
            print(f"missing {model_rel}; run models/make_student.py first", file=sys.stderr)
            return 1
        model = onnx.load(model_path)
        graph_input = model.graph.input[0]
        graph_output = model.graph.output[0]
        input_shape = dims(graph_input)
        channels = input_shape[1]
        feed = np.repeat(frames[input_key], channels, axis=1)
        session = ort.InferenceSession(
            str(model_path), options, providers=["CPUExecutionProvider"]
        )
        (output,) = session.run([graph_output.name], {graph_input.name: feed})
        output = np.ascontiguousarray(output, dtype=np.float32)
        output_file = f"{case}-output.npy"
        np.save(OUT_DIR / output_file, output)
        stats = {
            "min": float(output.min()),
            "max": float(output.max()),
            "mean": float(output.mean(dtype=np.float64)),
            "std": float(output.std(dtype=np.float64)),
        }
        cases_json.append({
            "case": case,
            "model": model_rel,
            "model_sha256": sha256(model_path),
            "model_committed": committed,
            "input": input_key,
            "input_name": graph_input.name,
            "input_shape": input_shape,
            "input_channel_replication": channels,
            "output_name": graph_output.name,
            "output_shape": list(output.shape),
            "output_file": output_file,
            "output_stats": stats,
        })
        print(f"{case}: {stats}")

    golden = {
        "generator": "tests/golden/make_model_golden.py",
        "onnxruntime_version": ort.__version__,
        "onnx_version": onnx.__version__,
        "numpy_version": np.__version__,
        "execution_provider": "CPUExecutionProvider",
        "intra_op_num_threads": 1,
        "inputs": inputs_json,
        "cases": cases_json,
    }
    (OUT_DIR / "golden.json").write_text(json.dumps(golden, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
