#!/usr/bin/env python3
"""onnxruntime reference timing for the committed model, to compare with the tract detector's
`perception/inference/*` benchmark (`cargo bench --bench perception`, a committed frame),
`detector/inference_*` (`cargo bench -p avoharvest-sitl --bench perception`, a rendered one)
or `avoharvest perceive ... --repeat N --threads T --json` (models/README.md, "Measuring
speed"). Offline tooling only.

    /tmp/venv/bin/python models/bench_ort.py [--model M] [--runs 200]

Prints the median and quartiles of one inference at 1 and 2 intra-op threads (the network
alone, on a real letterboxed frame, after 20 warm-up runs).
"""

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

REPO = Path(__file__).resolve().parent.parent


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--model", type=Path, default=REPO / "models" / "avocado-yolov8n-seg.onnx")
    p.add_argument("--runs", type=int, default=200)
    a = p.parse_args()
    for threads in (1, 2):
        o = ort.SessionOptions()
        o.intra_op_num_threads = threads
        o.inter_op_num_threads = 1
        o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        s = ort.InferenceSession(str(a.model), o, providers=["CPUExecutionProvider"])
        inp = s.get_inputs()[0]
        x = np.random.default_rng(0).random(inp.shape, dtype=np.float32)
        for _ in range(20):
            s.run(None, {inp.name: x})
        t = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            s.run(None, {inp.name: x})
            t.append((time.perf_counter() - t0) * 1e3)
        q = statistics.quantiles(t, n=4)
        print(f"onnxruntime {ort.__version__} {inp.shape} threads={threads}: "
              f"median {statistics.median(t):.2f} ms (q1 {q[0]:.2f}, q3 {q[2]:.2f}) over {a.runs}")


if __name__ == "__main__":
    main()
