#!/usr/bin/env python3
"""Writes reefscout's generated ONNX models: `assets/descriptor.onnx` and the test models in
`tests/fixtures/models/`. Deterministic: the same script and calibration give the same bytes.

    tools/make_models.py [--out-dir ROOT] [--check]
    tools/make_models.py --calibrate [--photos DIR]   # recompute tools/descriptor_calibration.json

The descriptor's constants live in `tools/descriptor_calibration.json` (see `descriptor.py`
for what they are). `--calibrate` recomputes them from the reef photos (default
`/work/shared/data/coral-photos`; needs Pillow) and seeded procedural textures, then builds.

Every test model takes `pixel_values` [B, 3, H, W] (all but the channels dynamic) with patch
size 14, and gives patch (r, c) the token [m0, m1, m2, q0, q1, q2]: m_k is the mean of input
channel k over the 14×14 patch and q_k the mean of its square, on the raw input values. CLS
is [1000]*6 and register i (0..3) is [-1000 - i]*6, so a test can check the slicing exactly.

`--check` runs each written model in onnxruntime on a non-square batch and compares it with
numpy.
"""
import argparse
import glob
import json
import os
import sys

import numpy as np
from onnx import TensorProto, helper

sys.dont_write_bytecode = True  # keep tools/ free of __pycache__ (not in .gitignore)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import descriptor  # noqa: E402
from onnx_graph import GraphBuilder, float_output, image_input, save  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CALIBRATION = os.path.join(ROOT, "tools", "descriptor_calibration.json")
DEFAULT_PHOTOS = "/work/shared/data/coral-photos"
PATCH = 14
TOKEN_DIM = 6
CLS_VALUE = 1000.0


def register_value(i):
    return -1000.0 - i


# ---------------------------------------------------------------- test models

def _patch_stats(g, x):
    """[B, P, 6] tokens: per-patch channel means, then per-patch means of squares."""
    mean = g.op("AveragePool", x, kernel_shape=[PATCH, PATCH], strides=[PATCH, PATCH])
    mean_sq = g.op("AveragePool", g.op("Mul", x, x), kernel_shape=[PATCH, PATCH],
                   strides=[PATCH, PATCH])
    stats = g.op("Concat", mean, mean_sq, axis=1)  # [B, 6, h, w]
    flat = g.op("Reshape", stats, g.ints([0, TOKEN_DIM, -1]))  # row-major over (r, c)
    return g.op("Transpose", flat, perm=[0, 2, 1])


def _constant_tokens(g, x, rows):
    """[B, len(rows), 6]: each row a constant token, repeated over the batch."""
    values = np.array([[v] * TOKEN_DIM for v in rows], np.float32)[None]
    batch = g.op("Slice", g.op("Shape", x), g.ints([0]), g.ints([1]))
    shape = g.op("Concat", batch, g.ints([len(rows), TOKEN_DIM]), axis=0)
    return g.op("Expand", g.const(values), shape)


def token_model(name, cls=False, registers=0, output="last_hidden_state", flatten=False,
                extra_input=None, post=None):
    g = GraphBuilder(name)
    x = "pixel_values"
    parts = []
    if cls:
        parts.append(_constant_tokens(g, x, [CLS_VALUE]))
    if registers:
        parts.append(_constant_tokens(g, x, [register_value(i) for i in range(registers)]))
    stats = _patch_stats(g, x)
    if post == "log":  # NaN where a patch's channel mean is negative (a dark patch)
        stats = g.op("Log", stats)
    elif post == "zero":  # every patch token is the zero vector
        stats = g.op("Mul", stats, g.const(np.zeros((1, 1, 1), np.float32)))
    parts.append(stats)
    tokens = g.op("Concat", *parts, axis=1) if len(parts) > 1 else parts[0]
    if flatten:
        g.op("Reshape", tokens, g.ints([0, -1]), name=output)
        out = float_output(output, ["batch", "values"])
    else:
        g.op("Identity", tokens, name=output)
        out = float_output(output, ["batch", "tokens", TOKEN_DIM])
    inputs = [image_input()]
    if extra_input:
        inputs.append(helper.make_tensor_value_info(
            extra_input, TensorProto.FLOAT, ["batch", 3, "height", "width"]))
    return g.model(inputs, [out], doc=f"reefscout test model {name} (tools/make_models.py)")


TEST_MODELS = {
    # file name: (builder kwargs, leading constant tokens, output name, rank-2 output)
    "tokens_p.onnx": dict(),
    "tokens_cls.onnx": dict(cls=True),
    "tokens_reg4.onnx": dict(cls=True, registers=4),
    "single_output.onnx": dict(cls=True, registers=4, output="features"),
    "bad_rank.onnx": dict(flatten=True),
    "two_inputs.onnx": dict(cls=True, extra_input="pixel_mask"),
    # Degenerate outputs, for the reliability tests: NaN for dark patches, all-zero tokens.
    "tokens_log.onnx": dict(post="log"),
    "tokens_zero.onnx": dict(post="zero"),
}


def expected_tokens(x, spec):
    """numpy reference of a test model's output for input x [B, 3, H, W]."""
    b, _, h, w = x.shape
    rows, cols = h // PATCH, w // PATCH
    blocks = x[:, :, :rows * PATCH, :cols * PATCH].astype(np.float64)
    blocks = blocks.reshape(b, 3, rows, PATCH, cols, PATCH)
    mean = blocks.mean(axis=(3, 5))
    mean_sq = (blocks**2).mean(axis=(3, 5))
    patches = np.concatenate([mean, mean_sq], 1).reshape(b, TOKEN_DIM, -1).transpose(0, 2, 1)
    if spec.get("post") == "log":
        with np.errstate(invalid="ignore", divide="ignore"):
            patches = np.log(patches)
    elif spec.get("post") == "zero":
        patches = patches * 0.0
    lead = []
    if spec.get("cls"):
        lead.append(CLS_VALUE)
    lead += [register_value(i) for i in range(spec.get("registers", 0))]
    lead_tokens = np.broadcast_to(np.array(lead)[None, :, None], (b, len(lead), TOKEN_DIM))
    tokens = np.concatenate([lead_tokens, patches], 1)
    return tokens.reshape(b, -1) if spec.get("flatten") else tokens


# ---------------------------------------------------------------- checks

def _session(path):
    import onnxruntime as ort

    return ort.InferenceSession(path, providers=["CPUExecutionProvider"])


def check_test_model(path, spec):
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1.0, size=(2, 3, 28, 42)).astype(np.float32)  # 2×3 patches, not square
    sess = _session(path)
    names = [i.name for i in sess.get_inputs()]
    feeds = {"pixel_values": x}
    if spec.get("extra_input"):
        feeds[spec["extra_input"]] = np.ones_like(x)
    assert names == list(feeds), f"{path}: inputs {names}"
    outs = sess.get_outputs()
    assert [o.name for o in outs] == [spec.get("output", "last_hidden_state")], f"{path}: outputs"
    got = sess.run(None, feeds)[0]
    want = expected_tokens(x, spec)
    assert got.shape == want.shape, f"{path}: shape {got.shape} != {want.shape}"
    assert (np.isnan(got) == np.isnan(want)).all(), f"{path}: NaN in other places"
    err = float(np.nan_to_num(np.abs(got - want)).max())
    assert err < 1e-5, f"{path}: max error {err}"
    return f"{os.path.basename(path)}: output {outs[0].name} {list(got.shape)} max |err| {err:.1e}"


def check_descriptor(path):
    sess = _session(path)
    rng = np.random.default_rng(8)
    lines = []
    for b, h, w in [(2, 518, 518), (1, 28, 42), (3, 14, 14)]:
        x = rng.normal(0.0, 1.0, size=(b, 3, h, w)).astype(np.float32)
        out = sess.run(None, {"pixel_values": x})[0]
        p = (h // PATCH) * (w // PATCH)
        assert out.shape[:2] == (b, 1 + descriptor.REGISTERS + p), f"{path}: shape {out.shape}"
        assert np.isfinite(out).all(), f"{path}: non-finite output"
        patches = out[:, 1 + descriptor.REGISTERS:]
        cls_err = float(np.abs(out[:, 0] - patches.mean(1)).max())
        assert cls_err < 1e-3, f"{path}: CLS is not the patch mean ({cls_err})"
        assert np.allclose(out[:, 1:5], out[:1, 1:5]), f"{path}: registers vary"
        lines.append(f"descriptor.onnx: [{b},3,{h},{w}] -> {list(out.shape)}")
    return "; ".join(lines)


# ---------------------------------------------------------------- main

def load_calibration(path):
    with open(path) as f:
        return json.load(f)


def write_calibration(cal, path):
    tmp = path + ".tmp"
    entries = descriptor.calibration_to_json(cal)
    with open(tmp, "w") as f:  # one key per line, each matrix row on a line of its own
        f.write("{\n")
        for i, (key, value) in enumerate(entries.items()):
            if isinstance(value, list) and value and isinstance(value[0], list):
                rows = ",\n  ".join(json.dumps(row) for row in value)
                text = f"[\n  {rows}\n ]"
            else:
                text = json.dumps(value)
            f.write(f" {json.dumps(key)}: {text}{',' if i + 1 < len(entries) else ''}\n")
        f.write("}\n")
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=ROOT, help="repository root to write into (default: this one)")
    ap.add_argument("--check", action="store_true", help="verify the written models with onnxruntime")
    ap.add_argument("--calibrate", action="store_true",
                    help="recompute the descriptor calibration from photos (needs Pillow)")
    ap.add_argument("--photos", default=DEFAULT_PHOTOS, help="folder of *.jpg for --calibrate")
    args = ap.parse_args()

    if args.calibrate:
        photos = sorted(glob.glob(os.path.join(args.photos, "*.jpg")))
        if not photos:
            sys.exit(f"no *.jpg in {args.photos}")
        try:
            cal = descriptor.calibrate(photos)
        except ImportError as e:
            sys.exit(f"--calibrate needs Pillow and onnxruntime ({e})")
        write_calibration(cal, CALIBRATION)
        print(f"wrote {CALIBRATION}")
    if not os.path.exists(CALIBRATION):
        sys.exit(f"{CALIBRATION} is missing: run with --calibrate")

    assets = os.path.join(args.out_dir, "assets")
    fixtures = os.path.join(args.out_dir, "tests", "fixtures", "models")
    os.makedirs(assets, exist_ok=True)
    os.makedirs(fixtures, exist_ok=True)

    written = []
    path = os.path.join(assets, "descriptor.onnx")
    size = save(descriptor.build_descriptor(load_calibration(CALIBRATION)), path)
    written.append((path, size, None))
    for name, spec in TEST_MODELS.items():
        path = os.path.join(fixtures, name)
        size = save(token_model(name.removesuffix(".onnx"), **spec), path)
        written.append((path, size, spec))
    for path, size, _ in written:
        print(f"wrote {os.path.relpath(path, args.out_dir)} ({size} bytes)")

    if args.check:
        for path, _, spec in written:
            print(check_descriptor(path) if spec is None else check_test_model(path, spec))


if __name__ == "__main__":
    main()
