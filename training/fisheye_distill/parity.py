"""Parity of one student across PyTorch, onnxruntime and the service's runner.

  python -m fisheye_distill.parity --checkpoint runs/full/student.pt \
      --onnx models/student-r18-320x192.onnx --binary target/release/fisheye-depth

Runs `fisheye-depth infer --dump-tensors` on one synthetic frame, then feeds the exact input
tensor the service built to PyTorch and to onnxruntime, and compares the three sigmoid outputs
(max absolute difference). Without --checkpoint, a seeded untrained student is exported.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np
import torch

from .evaluate import OnnxStudent
from .export import build_onnx, load_student
from .networks import DepthStudent


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=pathlib.Path)
    p.add_argument("--onnx", type=pathlib.Path, help="exported model (written if missing)")
    p.add_argument("--binary", type=pathlib.Path, required=True)
    p.add_argument("--backend", default="tract")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.checkpoint is not None:
        student = load_student(a.checkpoint)
    else:
        torch.manual_seed(0)
        student = DepthStudent().eval()
    work = pathlib.Path(tempfile.mkdtemp(prefix="parity-"))
    onnx_path = a.onnx or work / "student.onnx"
    if not onnx_path.exists():
        onnx_path.write_bytes(build_onnx(student, "parity").SerializeToString())
    subprocess.run([str(a.binary), "infer", "--model", str(onnx_path), "--backend", a.backend,
                    "--out", str(work / "infer"), "--frames", "1", "--save", "depth",
                    "--dump-tensors"], check=True, capture_output=True)
    tensors = work / "infer" / "tensors"
    stem = sorted(tensors.glob("*.input.npy"))[0].name.split(".")[0]
    x = np.load(tensors / f"{stem}.input.npy").astype(np.float32)
    rust = np.load(tensors / f"{stem}.output.npy").reshape(1, 1, 384, 640)
    x3 = np.broadcast_to(x.reshape(1, -1, 384, 640)[:, :1], (1, 3, 384, 640)).copy()
    with torch.no_grad():
        torch_out = student(torch.from_numpy(x3))[0].numpy()
    session = OnnxStudent(onnx_path).session
    ort_out = session.run(None, {"image": x3})[0]
    result = {
        "model": str(onnx_path),
        "backend": a.backend,
        "max_abs_torch_vs_onnxruntime": float(np.abs(torch_out - ort_out).max()),
        "max_abs_onnxruntime_vs_service": float(np.abs(ort_out - rust).max()),
        "max_abs_torch_vs_service": float(np.abs(torch_out - rust).max()),
        "output_mean": float(ort_out.mean()),
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
