#!/usr/bin/env python3
"""How the student's cost grows with the network input: the same ResNet18 / Monodepth2 student
built at several input sizes (models/make_student.py with its size constants set), timed with
onnxruntime (CPU), next to its analytic MAC count.

  python scripts/bench_resolution.py [--threads 2] [--runs 5]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "models"))
import make_student  # noqa: E402

# Width x height, each a multiple of 32 (the encoder's stride), around the paper's 640x384.
SIZES = [(320, 192), (480, 288), (640, 384), (960, 576)]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"onnxruntime {ort.__version__}, {args.threads} intra-op threads, median of {args.runs}")
    print(f"{'input':>9} {'GMAC':>7} {'ms':>9} {'ms/GMAC':>8} {'GFLOP/s':>8}")
    with tempfile.TemporaryDirectory() as folder:
        for width, height in SIZES:
            make_student.WIDTH_PX, make_student.HEIGHT_PX = width, height
            model, macs = make_student.build_student()
            path = pathlib.Path(folder) / f"student-{width}x{height}.onnx"
            path.write_bytes(model.SerializeToString())
            options = ort.SessionOptions()
            options.intra_op_num_threads = args.threads
            options.inter_op_num_threads = 1
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            name = session.get_inputs()[0].name
            frame = np.random.default_rng(0).random((1, 3, height, width), dtype=np.float32)
            session.run(None, {name: frame})
            times_ms = []
            for _ in range(args.runs):
                start = time.perf_counter()
                session.run(None, {name: frame})
                times_ms.append((time.perf_counter() - start) * 1e3)
            ms = statistics.median(times_ms)
            print(f"{width:>4}x{height:<4} {macs / 1e9:>7.2f} {ms:>9.1f} {ms / (macs / 1e9):>8.1f} "
                  f"{2 * macs / (ms / 1e3) / 1e9:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
