#!/usr/bin/env python3
"""Exports a real DINOv2 from torch.hub to ONNX with the interface reefscout's `--model` expects.

    tools/export_dinov2.py [--model s|b|l|g] [--registers] [--size 518] [--batch-dynamic]
                           [--opset 17] [--out FILE]

Needs PyTorch and internet access (torch.hub downloads `facebookresearch/dinov2` and the
weights of `dinov2_vit{s,b,l,g}14[_reg]`); neither is available on the build machine, so it
imports torch only when run.

The ONNX model takes `pixel_values` [1, 3, size, size] float32, ImageNet-normalised (or
[batch, 3, size, size] with --batch-dynamic), and returns `last_hidden_state`
[B, 1 + R + (size/14)², d]: the CLS token, the R register tokens (R = 4 with --registers,
else 0), then the patch tokens row-major, all after the final LayerNorm (`forward_features`'
`x_norm_clstoken`, `x_norm_regtokens`, `x_norm_patchtokens`). d is 384, 768, 1024 or 1536.

Why a fixed size: DINOv2 adapts its position embedding to the input in Python
(`interpolate_pos_encoding`). At the training resolution (518, a 37×37 grid) it returns the
embedding as is; at any other size it resizes the embedding grid by bicubic interpolation
with a scale factor computed from that size. The ONNX exporter traces one call, so those
decisions and factors become constants of the graph: an export only works at exactly the size
it was traced at, and a graph with dynamic height and width gives wrong tokens (or fails) at
any other size. So this script exports at exactly --size (default 518) with a static spatial
shape; only the batch can be dynamic. Export once per size if you need another.

xFormers' fused attention does not export, so XFORMERS_DISABLED=1 is set before loading.
ViT-g (1.1B parameters) exceeds protobuf's 2 GB limit; torch then stores the weights as
external data next to the .onnx file, which must stay together. If onnxruntime is installed,
the export is checked against torch on a random input.
"""
import argparse
import inspect
import os
import sys

PATCH = 14
DIMS = {"s": 384, "b": 768, "l": 1024, "g": 1536}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=sorted(DIMS), default="b", help="ViT size (default b, the paper's)")
    ap.add_argument("--registers", action="store_true", help="the variant with 4 register tokens")
    ap.add_argument("--size", type=int, default=518, help="input side in pixels, a multiple of 14")
    ap.add_argument("--batch-dynamic", action="store_true", help="make the batch dimension dynamic")
    ap.add_argument("--opset", type=int, default=17, help="ONNX opset, at least 17")
    ap.add_argument("--out", help="output file (default dinov2_vit<m>14[_reg]_<size>.onnx)")
    args = ap.parse_args()
    if args.size % PATCH or args.size < PATCH:
        sys.exit(f"--size {args.size} is not a positive multiple of {PATCH}")
    if args.opset < 17:
        sys.exit(f"--opset {args.opset}: at least 17 is needed (LayerNormalization)")
    try:
        import torch
    except ImportError:
        sys.exit("export_dinov2.py needs PyTorch (pip install torch) and internet access; torch is not installed")

    name = f"dinov2_vit{args.model}14{'_reg' if args.registers else ''}"
    out = args.out or f"{name}_{args.size}.onnx"
    os.environ.setdefault("XFORMERS_DISABLED", "1")
    backbone = torch.hub.load("facebookresearch/dinov2", name).eval()

    class LastHiddenState(torch.nn.Module):
        """[CLS, registers, patches] after the final norm, as one [B, T, d] tensor."""

        def __init__(self, vit):
            super().__init__()
            self.vit = vit

        def forward(self, pixel_values):
            f = self.vit.forward_features(pixel_values)
            return torch.cat([f["x_norm_clstoken"].unsqueeze(1), f["x_norm_regtokens"],
                              f["x_norm_patchtokens"]], dim=1)

    wrapper = LastHiddenState(backbone).eval()
    dummy = torch.randn(1, 3, args.size, args.size)
    kwargs = dict(input_names=["pixel_values"], output_names=["last_hidden_state"],
                  opset_version=args.opset, do_constant_folding=True)
    if args.batch_dynamic:
        kwargs["dynamic_axes"] = {"pixel_values": {0: "batch"}, "last_hidden_state": {0: "batch"}}
    if "dynamo" in inspect.signature(torch.onnx.export).parameters:
        kwargs["dynamo"] = False  # the TorchScript exporter, which honours dynamic_axes as given
    with torch.no_grad():
        expected = wrapper(dummy).numpy()
        torch.onnx.export(wrapper, (dummy,), out, **kwargs)
    registers = 4 if args.registers else 0
    tokens = 1 + registers + (args.size // PATCH) ** 2
    if expected.shape != (1, tokens, DIMS[args.model]):
        sys.exit(f"unexpected output shape {expected.shape}, wanted {(1, tokens, DIMS[args.model])}")
    print(f"wrote {out}: last_hidden_state [B, {tokens}, {DIMS[args.model]}] "
          f"(CLS, {registers} registers, {tokens - 1 - registers} patches)")
    try:
        import numpy as np
        import onnxruntime as ort
    except ImportError:
        print("onnxruntime is not installed: the export was not checked")
        return
    sess = ort.InferenceSession(out, providers=["CPUExecutionProvider"])
    got = sess.run(None, {"pixel_values": dummy.numpy()})[0]
    err = float(np.abs(got - expected).max())
    print(f"onnxruntime vs torch: max |difference| {err:.2e}")
    if not err < 1e-2:
        sys.exit(f"{out}: onnxruntime's output differs from torch's by {err}")


if __name__ == "__main__":
    main()
