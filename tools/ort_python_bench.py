#!/usr/bin/env python3
"""Times an image model in onnxruntime from Python, as a baseline for reefscout's Rust embed path.

    tools/ort_python_bench.py --model M [--batch 1] [--size 518] [--iters 5] [--warmup 1] [--threads 0]

It feeds random ImageNet-normalised pixels (uniform [0, 1] RGB, then (x - mean) / std) to
the input `pixel_values` (or the model's only input) and prints one JSON line:
{"model", "batch", "size", "images_per_s", "seconds_per_batch", ...}; seconds_per_batch is
the median over --iters runs after --warmup untimed ones.

Session options are the ones the Rust side uses, which are onnxruntime's defaults: the CPU
execution provider, graph optimisation ORT_ENABLE_ALL, sequential execution, and
intra_op_num_threads = 0, which lets onnxruntime pick one thread per physical core.
--threads T sets intra_op_num_threads to T instead.
"""
import argparse
import json
import os
import statistics
import sys
import time

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--size", type=int, default=518)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0, help="intra-op threads; 0 = onnxruntime's default")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.batch < 1 or args.size < 1 or args.iters < 1 or args.warmup < 0 or args.threads < 0:
        sys.exit("--batch, --size and --iters must be at least 1; --warmup and --threads at least 0")
    try:
        import numpy as np
        import onnxruntime as ort
    except ImportError as e:
        sys.exit(f"ort_python_bench.py needs numpy and onnxruntime ({e})")
    if not os.path.isfile(args.model):
        sys.exit(f"{args.model}: no such file")

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = args.threads
    try:
        sess = ort.InferenceSession(args.model, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        sys.exit(f"{args.model}: onnxruntime could not load it: {str(e).splitlines()[0]}")
    inputs = sess.get_inputs()
    named = [i for i in inputs if i.name == "pixel_values"]
    if not named and len(inputs) != 1:
        sys.exit(f"{args.model}: no input named pixel_values and {len(inputs)} inputs")
    inp = (named or inputs)[0]
    want = [args.batch, 3, args.size, args.size]
    for axis, (dim, value) in enumerate(zip(inp.shape, want)):
        if isinstance(dim, int) and dim != value:
            sys.exit(f"{args.model}: input {inp.name} has static dim {axis} = {dim}, "
                     f"but the run needs {value} (shape {want})")

    rng = np.random.default_rng(args.seed)
    pixels = rng.uniform(0.0, 1.0, size=(args.batch, args.size, args.size, 3)).astype(np.float32)
    x = ((pixels - np.array(MEAN, np.float32)) / np.array(STD, np.float32)).transpose(0, 3, 1, 2)
    x = np.ascontiguousarray(x)
    feeds = {inp.name: x}
    for _ in range(args.warmup):
        sess.run(None, feeds)
    times = []
    for _ in range(args.iters):
        t0 = time.perf_counter()
        out = sess.run(None, feeds)
        times.append(time.perf_counter() - t0)
    sec = statistics.median(times)
    print(json.dumps({
        "model": args.model,
        "batch": args.batch,
        "size": args.size,
        "images_per_s": args.batch / sec,
        "seconds_per_batch": sec,
        "iters": args.iters,
        "warmup": args.warmup,
        "intra_op_threads": args.threads,
        "output_shape": list(out[0].shape),
        "onnxruntime": ort.__version__,
    }))


if __name__ == "__main__":
    main()
