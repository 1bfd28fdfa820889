#!/usr/bin/env python3
"""Median onnxruntime (CPU) latency of an ONNX depth model, for comparison with the service.

  python models/bench_onnxruntime.py models/student-r18-untrained.onnx --threads 1 2 --runs 10

--input X.npy feeds a given input (float32, the model's input shape) instead of a random one.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--input", help="float32 .npy of the model's input shape")
    args = parser.parse_args(argv)

    for threads in args.threads:
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        session = ort.InferenceSession(args.model, options, providers=["CPUExecutionProvider"])
        graph_input = session.get_inputs()[0]
        shape = [int(d) for d in graph_input.shape]
        if args.input:
            frame = np.load(args.input).astype(np.float32).reshape(shape)
        else:
            frame = np.random.default_rng(0).random(shape, dtype=np.float32)
        feed = {graph_input.name: frame}
        for _ in range(args.warmup):
            session.run(None, feed)
        times_ms = []
        for _ in range(args.runs):
            start = time.perf_counter()
            session.run(None, feed)
            times_ms.append((time.perf_counter() - start) * 1e3)
        print(
            f"{args.model}: intra_op_threads={threads} median {statistics.median(times_ms):.1f} ms "
            f"(min {min(times_ms):.1f}, max {max(times_ms):.1f}, {args.runs} runs, "
            f"onnxruntime {ort.__version__})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
