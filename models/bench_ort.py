#!/usr/bin/env python3
"""onnxruntime reference timing for the committed model, to compare with the tract detector's
`perception/inference/*` benchmark (`cargo bench --bench perception`, a committed frame),
`detector/inference_*` (`cargo bench -p avoharvest-sitl --bench perception`, a rendered one)
or `avoharvest perceive ... --repeat N --threads T --json` (models/README.md, "Measuring
speed"). Offline tooling only.

    /tmp/venv/bin/python models/bench_ort.py [--model M] [--runs 200] [--head]

Prints the median and quartiles of one inference at 1 and 2 intra-op threads (the network
alone, on a real letterboxed frame, after 20 warm-up runs). `--head` runs the graph the
detector runs: the export cut before its box decoding (outputs: the detect head, the mask
coefficients, the prototypes; `src/perception/detector.rs`, `detect_head`), so that the two
times are of the same work; it needs the `onnx` package besides onnxruntime.

    /tmp/venv/bin/python models/bench_ort.py --profile [--runs 30] [--json]

times each node as well (onnxruntime's own profiler) and prints, per thread count, the median
per kind of operation of its summed time per run and the ten slowest nodes, as `avoharvest
perceive --profile` does for tract; `--json` prints the same as one JSON object per thread
count.
"""

import argparse
import json
import os
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import onnxruntime as ort

REPO = Path(__file__).resolve().parent.parent


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--model", type=Path, default=REPO / "models" / "avocado-yolov8n-seg.onnx")
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--profile", action="store_true", help="time each node (onnxruntime's profiler)")
    p.add_argument("--json", action="store_true", help="with --profile: one JSON object per thread count")
    p.add_argument("--head", action="store_true", help="cut the box decoding off, as the detector does")
    a = p.parse_args()
    model = head_only(a.model) if a.head else str(a.model)
    for threads in (1, 2):
        if a.profile:
            profile(model, threads, a.runs, a.json)
            continue
        o = ort.SessionOptions()
        o.intra_op_num_threads = threads
        o.inter_op_num_threads = 1
        o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        s = ort.InferenceSession(model, o, providers=["CPUExecutionProvider"])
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
        print(f"onnxruntime {ort.__version__} {inp.shape}{' head' if a.head else ''} threads={threads}: "
              f"median {statistics.median(t):.2f} ms (q1 {q[0]:.2f}, q3 {q[2]:.2f}) over {a.runs}")


def head_only(path):
    """The export's bytes cut as the detector cuts it: output0 is cat(boxes, sigmoid(class
    logits), mask coefficients), the logits split from the detect head; the outputs become
    the head, the coefficients and the prototypes, and the box decoding goes."""
    import onnx
    import onnx.utils

    # The extractor finds the new outputs' types among the inferred value infos.
    m = onnx.shape_inference.infer_shapes(onnx.load(str(path)))
    made = {o: n for n in m.graph.node for o in n.output}
    cat = made[m.graph.output[0].name]
    sigmoid = made[cat.input[1]]
    split = made[sigmoid.input[0]]
    assert (cat.op_type, sigmoid.op_type, split.op_type) == ("Concat", "Sigmoid", "Split"), \
        "output0 is not a YOLOv8-seg detect head"
    outputs = [split.input[0], cat.input[2], m.graph.output[1].name]
    cut = onnx.utils.Extractor(m).extract_model([i.name for i in m.graph.input], outputs)
    return cut.SerializeToString()


def profile(model, threads, runs, as_json):
    """Per-node times from onnxruntime's profiler over `runs` runs after 20 warm-up runs."""
    o = ort.SessionOptions()
    o.intra_op_num_threads = threads
    o.inter_op_num_threads = 1
    o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    with tempfile.TemporaryDirectory() as tmp:
        o.enable_profiling = True
        o.profile_file_prefix = os.path.join(tmp, "ort")
        s = ort.InferenceSession(model, o, providers=["CPUExecutionProvider"])
        inp = s.get_inputs()[0]
        x = np.random.default_rng(0).random(inp.shape, dtype=np.float32)
        for _ in range(20 + runs):
            s.run(None, {inp.name: x})
        with open(s.end_profiling()) as f:
            events = json.load(f)
    # Node events carry the run they belong to only by order: each run visits every node
    # once, so the n-th visit of a node is run n; the 20 warm-up runs are dropped.
    visits = defaultdict(list)
    kind = {}
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        name = e["name"][: -len("_kernel_time")]
        visits[name].append(e["dur"] / 1e3)
        kind[name] = e["args"].get("op_name", "?")
    per_node = {n: v[20:] for n, v in visits.items() if len(v) > 20}
    n_runs = min((len(v) for v in per_node.values()), default=0)
    by_kind = defaultdict(lambda: [0.0] * n_runs)
    count = defaultdict(int)
    for n, v in per_node.items():
        count[kind[n]] += 1
        for r in range(n_runs):
            by_kind[kind[n]][r] += v[r]
    ops = sorted(((k, count[k], statistics.median(v)) for k, v in by_kind.items()),
                 key=lambda t: -t[2])
    nodes = sorted(((n, kind[n], statistics.median(v)) for n, v in per_node.items()),
                   key=lambda t: -t[2])
    total = statistics.median([sum(v[r] for v in per_node.values()) for r in range(n_runs)]) if n_runs else 0.0
    if as_json:
        print(json.dumps({"onnxruntime": ort.__version__, "threads": threads, "runs": n_runs,
                          "network_ms": round(total, 3),
                          "ops": [{"op": k, "nodes": c, "ms": round(m, 3)} for k, c, m in ops],
                          "nodes": [{"name": n, "op": k, "ms": round(m, 3)} for n, k, m in nodes]}))
        return
    print(f"onnxruntime {ort.__version__} threads={threads}: medians of {n_runs} runs, "
          f"nodes sum to {total:.1f} ms")
    for k, c, m in ops:
        print(f"    {k:<24} {c:>3} node(s) {m:>7.2f} ms {100 * m / max(total, 1e-9):>5.1f} %")
    print("  slowest nodes:")
    for n, k, m in nodes[:10]:
        print(f"    {k:<24} {n:<48} {m:.2f} ms")


if __name__ == "__main__":
    main()
