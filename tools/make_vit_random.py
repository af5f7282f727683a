#!/usr/bin/env python3
"""Writes a ViT-B/14-sized ONNX model with seeded random weights, for timing only.

    tools/make_vit_random.py [--out /tmp/vitb_random.onnx] [--batch-dynamic] [--size 518]
                             [--dim 768 --depth 12 --heads 12 --mlp 3072]

It has DINOv2 ViT-B/14's shape and cost, not its weights: a 14×14 stride-14 patch-embedding
conv to d=768, a CLS token, a learned position embedding (1 + (size/14)² tokens, 1370 at
518), 12 pre-LayerNorm blocks (12 heads, MLP 3072, exact GELU through Erf since opset 17 has
no Gelu op, LayerScale like DINOv2), a final LayerNorm, and the output `last_hidden_state`
[B, 1370, 768]. The input `pixel_values` is static [1, 3, size, size] unless --batch-dynamic.

The weights (~86M parameters, ~350 MB) are generated, never committed: the default output is
outside the repository. Weights are N(0, 0.02²) from a seeded numpy generator, so activations
stay finite and the file is the same on every run. `--dim`, `--depth`, `--heads` and `--mlp`
shrink it (the embed tests build a tiny one to compare bf16 with f32 on a transformer).
"""
import argparse
import os
import sys

import numpy as np

sys.dont_write_bytecode = True  # keep tools/ free of __pycache__ (not in .gitignore)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from onnx_graph import GraphBuilder, float_output, save  # noqa: E402
from onnx import TensorProto, helper  # noqa: E402

PATCH = 14
DIM = 768
DEPTH = 12
HEADS = 12
MLP = 3072
LN_EPS = 1e-6


def build(size, batch_dynamic, seed=0, DIM=DIM, DEPTH=DEPTH, HEADS=HEADS, MLP=MLP):
    if size % PATCH:
        raise SystemExit(f"--size {size} is not a multiple of {PATCH}")
    rng = np.random.default_rng(seed)

    def weight(*shape, std=0.02):
        return (rng.standard_normal(shape, dtype=np.float32) * std).astype(np.float32)

    tokens = 1 + (size // PATCH) ** 2
    head_dim = DIM // HEADS
    g = GraphBuilder("vitb14_random")
    x = g.op("Conv", "pixel_values", g.const(weight(DIM, 3, PATCH, PATCH)),
             g.const(np.zeros(DIM, np.float32)), kernel_shape=[PATCH, PATCH], strides=[PATCH, PATCH])
    x = g.op("Transpose", g.op("Reshape", x, g.ints([0, DIM, -1])), perm=[0, 2, 1])  # [B, P, D]
    batch = g.op("Slice", g.op("Shape", "pixel_values"), g.ints([0]), g.ints([1]))
    cls = g.op("Expand", g.const(weight(1, 1, DIM)), g.op("Concat", batch, g.ints([1, DIM]), axis=0))
    x = g.op("Add", g.op("Concat", cls, x, axis=1), g.const(weight(1, tokens, DIM)))

    def layer_norm(t):
        return g.op("LayerNormalization", t, g.const(np.ones(DIM, np.float32)),
                    g.const(np.zeros(DIM, np.float32)), axis=-1, epsilon=LN_EPS)

    def linear(t, n_in, n_out):
        return g.op("Add", g.op("MatMul", t, g.const(weight(n_in, n_out))),
                    g.const(np.zeros(n_out, np.float32)))

    def heads(t, perm):  # [B, N, D] -> [B, H, N, d] (or [B, H, d, N] for keys)
        return g.op("Transpose", g.op("Reshape", t, g.ints([0, 0, HEADS, head_dim])), perm=perm)

    for _ in range(DEPTH):
        h = layer_norm(x)
        q = heads(linear(h, DIM, DIM), [0, 2, 1, 3])
        k = heads(linear(h, DIM, DIM), [0, 2, 3, 1])
        v = heads(linear(h, DIM, DIM), [0, 2, 1, 3])
        scores = g.op("Mul", g.op("MatMul", q, k), g.const(np.float32(head_dim ** -0.5)))
        att = g.op("MatMul", g.op("Softmax", scores, axis=-1), v)  # [B, H, N, d]
        att = g.op("Reshape", g.op("Transpose", att, perm=[0, 2, 1, 3]), g.ints([0, 0, DIM]))
        att = g.op("Mul", linear(att, DIM, DIM), g.const(np.full(DIM, 0.1, np.float32)))  # LayerScale
        x = g.op("Add", x, att)
        h = linear(layer_norm(x), DIM, MLP)
        gelu = g.op("Mul", g.op("Mul", h, g.const(np.float32(0.5))),
                    g.op("Add", g.op("Erf", g.op("Mul", h, g.const(np.float32(2 ** -0.5)))),
                         g.const(np.float32(1.0))))
        mlp = g.op("Mul", linear(gelu, MLP, DIM), g.const(np.full(DIM, 0.1, np.float32)))
        x = g.op("Add", x, mlp)
    g.op("Identity", layer_norm(x), name="last_hidden_state")

    b = "batch" if batch_dynamic else 1
    inputs = [helper.make_tensor_value_info("pixel_values", TensorProto.FLOAT, [b, 3, size, size])]
    outputs = [float_output("last_hidden_state", [b, tokens, DIM])]
    return g.model(inputs, outputs, doc="random-weight ViT-B/14 for timing (tools/make_vit_random.py)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/vitb_random.onnx", help="output path (keep it outside the repo)")
    ap.add_argument("--batch-dynamic", action="store_true", help="make the batch dimension dynamic")
    ap.add_argument("--size", type=int, default=518, help="input side in pixels, a multiple of 14")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dim", type=int, default=DIM, help="token dimension (a multiple of --heads)")
    ap.add_argument("--depth", type=int, default=DEPTH, help="transformer blocks")
    ap.add_argument("--heads", type=int, default=HEADS)
    ap.add_argument("--mlp", type=int, default=MLP, help="MLP hidden width")
    args = ap.parse_args()
    if args.dim % args.heads:
        raise SystemExit(f"--dim {args.dim} is not a multiple of --heads {args.heads}")
    model = build(args.size, args.batch_dynamic, args.seed, args.dim, args.depth, args.heads, args.mlp)
    n_params = sum(int(np.prod(t.dims)) for t in model.graph.initializer)
    size = save(model, args.out)
    print(f"wrote {args.out}: {n_params / 1e6:.1f}M parameters, {size / 2**20:.0f} MiB")


if __name__ == "__main__":
    main()
