#!/usr/bin/env python3
"""Rewrites an ONNX model so that ONNX Runtime runs it as OpenVINO's CPU plugin runs it under
`INFERENCE_PRECISION_HINT=bf16`, for machines without a bf16 unit (where OpenVINO runs f32).

    tools/bf16_emulate.py --model assets/descriptor.onnx --out emulated.onnx

What OpenVINO does in bf16 (its CPU plugin, `Graph::EnforceInferencePrecision`): every node
takes and gives bf16 tensors, computing inside in f32; Conv and MatMul weights are bf16;
constants of elementwise ops stay f32; the tail of the graph after the last Conv or MatMul
stays f32. This tool rounds to bf16 (round to nearest even, by a Cast to bfloat16 and back)
the output of every float-valued node outside that tail, and the weights of every Conv and
MatMul. OpenVINO fuses chains of elementwise ops into one node and rounds only its output,
so this rounds more often than OpenVINO does: its cosine is a lower bound. On the old
descriptor (√(E[x²] − E[x]²) and friends) it gave 0.9946 / 0.9941 where OpenVINO on AMX
measured 0.995 / 0.994.

Needs onnx and numpy only; the output has the model's interface, so `reefscout embed` runs it.
"""
import argparse
import os
import sys

import numpy as np

sys.dont_write_bytecode = True  # keep tools/ free of __pycache__ (not in .gitignore)

import onnx  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

# Ops whose second input is a weight OpenVINO runs in bf16; they also end the f32 tail.
WEIGHTED = {"Conv", "MatMul", "Gemm"}


def to_bf16(a):
    """Rounds f32 values to bf16 (nearest, ties to even) and back to f32."""
    bits = np.ascontiguousarray(a, np.float32).view(np.uint32).astype(np.uint64)
    bits = (bits + 0x7FFF + ((bits >> 16) & 1)) & 0xFFFF0000
    return bits.astype(np.uint32).view(np.float32)


def tail_nodes(graph):
    """Nodes OpenVINO keeps in f32: from the outputs back to (not through) the last Conv/MatMul."""
    producer = {o: n for n in graph.node for o in n.output}
    tail, stack = set(), [o.name for o in graph.output]
    while stack:
        node = producer.get(stack.pop())
        if node is None or node.name in tail or node.op_type in WEIGHTED:
            continue
        tail.add(node.name)
        stack.extend(node.input)
    return tail


def emulate(model):
    """The model with bf16 round trips after every float node output outside the tail and
    its Conv/MatMul weights rounded to bf16."""
    model = onnx.shape_inference.infer_shapes(model)
    graph = model.graph
    types = {v.name: v.type.tensor_type.elem_type
             for v in list(graph.value_info) + list(graph.input) + list(graph.output)}
    inits = {t.name: t for t in graph.initializer}
    for node in graph.node:
        if node.op_type in WEIGHTED and len(node.input) > 1 and node.input[1] in inits:
            t = inits[node.input[1]]
            t.CopyFrom(numpy_helper.from_array(to_bf16(numpy_helper.to_array(t)), t.name))
    tail = tail_nodes(graph)
    outputs = {o.name for o in graph.output}
    nodes, renamed = [], {}
    for node in graph.node:
        for k, name in enumerate(node.input):
            node.input[k] = renamed.get(name, name)
        nodes.append(node)
        out = node.output[0]
        if node.name in tail or out in outputs or types.get(out) != TensorProto.FLOAT:
            continue
        nodes.append(helper.make_node("Cast", [out], [out + "_bf16"], to=TensorProto.BFLOAT16))
        nodes.append(helper.make_node("Cast", [out + "_bf16"], [out + "_rounded"], to=TensorProto.FLOAT))
        renamed[out] = out + "_rounded"
    del graph.node[:]
    graph.node.extend(nodes)
    del graph.value_info[:]
    onnx.checker.check_model(model)
    return model


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="ONNX model to rewrite")
    ap.add_argument("--out", required=True, help="where to write the emulating model")
    args = ap.parse_args()
    try:
        model = onnx.load(args.model)
    except Exception as e:  # a missing file, or bytes that are not a model
        sys.exit(f"--model {args.model}: cannot read it as ONNX ({e})")
    out = emulate(model)
    tmp = args.out + ".tmp"
    with open(tmp, "wb") as f:
        f.write(out.SerializeToString(deterministic=True))
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
