#!/usr/bin/env python3
"""Checks that a DINOv2-interface model's patch tokens tell reef textures apart, on the real
photos: cosine within a texture against across textures, top-k purity and one-shot matching.

    tools/eval_descriptor.py [--model assets/descriptor.onnx] [--photos DIR] [--json FILE]

The photos (`/work/shared/data/coral-photos`, CC BY-NC-SA, never copied into the repository)
are resized so the shorter side is 518, centre-cropped and ImageNet-normalised. `REGIONS` are
hand-drawn rectangles of patches (rows r0..r1, columns c0..c1, half-open, on the 37×37 grid),
picked by looking at the photos; they are rough, so boundary patches are sometimes mixed.
Needs Pillow and onnxruntime. Works with any model of this interface (a real DINOv2 export
too), so the numbers can be compared.

Metrics, over labelled patches, cosine on L2-normalised patch tokens:
- within / across: mean cosine of pairs of the same / different texture;
- random pairs: mean cosine of random patch pairs over whole images;
- top-k: share of each patch's k nearest labelled patches with its texture, skipping patches
  touching it in the same image (neighbours are trivially alike);
- cross-image top-k: the same, only over other images, for textures present in several;
- one-shot at σ: 5 exemplars of a texture from one image; recall = share of that texture's
  patches elsewhere whose max-cosine reaches σ, false positives = share of other textures'
  patches that do (20 draws, seeded).
"""
import argparse
import glob
import json
import os
import sys
import time

import numpy as np

sys.dont_write_bytecode = True  # keep tools/ free of __pycache__ (not in .gitignore)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

PHOTOS = "/work/shared/data/coral-photos"
SIDE = 37
# In every photo: the frame's blue floats (top) and the white-and-orange tape on its bottom bar.
COMMON = {
    "blue_plastic": [(3, 5, 8, 11), (3, 5, 28, 31)],
    "frame_tape": [(33, 35, 6, 10), (33, 35, 17, 21), (33, 35, 27, 31)],
}
REGIONS = {
    "quadrat_05.jpg": {"acropora_table": [(8, 15, 15, 21), (18, 22, 17, 21), (17, 21, 24, 29)],
                       "branching_brown": [(25, 29, 7, 12)]},
    "quadrat_06.jpg": {"rubble": [(10, 20, 10, 20)], "outside_frame": [(20, 30, 0, 3)]},
    "quadrat_07.jpg": {"massive_orange": [(16, 27, 11, 20), (26, 30, 7, 12)],
                       "branching_brown": [(14, 20, 25, 30)]},
    "quadrat_08.jpg": {"pocillopora_white": [(9, 14, 23, 28)]},
    "quadrat_09.jpg": {"rubble": [(11, 29, 11, 24)], "outside_frame": [(8, 30, 0, 3)]},
    "quadrat_10.jpg": {"massive_orange": [(21, 29, 11, 17), (25, 31, 22, 31)]},
    "quadrat_11.jpg": {"massive_pale": [(8, 15, 23, 29)], "outside_frame": [(8, 30, 0, 3)]},
}


def label_grid(names):
    classes = sorted(set(COMMON) | {c for regions in REGIONS.values() for c in regions})
    labels = -np.ones((len(names), SIDE, SIDE), int)
    for i, name in enumerate(names):
        for cls, rects in list(COMMON.items()) + list(REGIONS.get(name, {}).items()):
            for r0, r1, c0, c1 in rects:
                labels[i, r0:r1, c0:c1] = classes.index(cls)
    return classes, labels.reshape(len(names), -1)


def patch_tokens(model_path, images, threads=0):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(model_path, opts, providers=["CPUExecutionProvider"])
    out_name = sess.get_outputs()[0].name
    tokens, times = [], []
    sess.run(None, {"pixel_values": images[:1]})  # warm-up
    for img in images:
        t0 = time.perf_counter()
        out = sess.run([out_name], {"pixel_values": img[None]})[0]
        times.append(time.perf_counter() - t0)
        tokens.append(out[0, out.shape[1] - SIDE * SIDE:])  # patches are the last P tokens
    return np.stack(tokens), times


def evaluate(tokens, classes, labels, k=10, sigma=0.3, draws=20, seed=0):
    n, p, d = tokens.shape
    x = tokens.reshape(-1, d).astype(np.float64)
    x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    lab = labels.reshape(-1)
    img = np.repeat(np.arange(n), p)
    row, col = np.tile(np.arange(p) // SIDE, n), np.tile(np.arange(p) % SIDE, n)
    sel = np.where(lab >= 0)[0]
    xs, ls, im = x[sel], lab[sel], img[sel]
    sim = xs @ xs.T
    eye = np.eye(len(sel), dtype=bool)
    same = (ls[:, None] == ls[None]) & ~eye
    rng = np.random.default_rng(seed)
    a, b = rng.integers(len(x), size=(2, 50000))
    touching = (im[:, None] == im[None]) & (np.abs(row[sel][:, None] - row[sel][None]) <= 1) \
        & (np.abs(col[sel][:, None] - col[sel][None]) <= 1)
    top = np.argsort(-np.where(touching, -np.inf, sim), axis=1)[:, :k]
    other_image = np.where(im[:, None] == im[None], -np.inf, sim)
    multi = np.array([len(set(im[ls == c])) > 1 for c in range(len(classes))])[ls]
    top_x = np.argsort(-other_image[multi], axis=1)[:, :k]
    report = {
        "within": float(sim[same].mean()),
        "across": float(sim[~same & ~eye].mean()),
        "random_pairs": float((x[a] * x[b]).sum(1).mean()),
        f"top{k}": float((ls[top] == ls[:, None]).mean()),
        f"cross_image_top{k}": float((ls[top_x] == ls[multi][:, None]).mean()),
        "classes": {},
    }
    recalls, fps = [], []
    for ci, cls in enumerate(classes):
        members = sel[ls == ci]
        rec, fp = [], []
        for _ in range(draws):
            source = rng.choice(np.unique(img[members]))
            ex = rng.choice(members[img[members] == source], 5, replace=False)
            score = (x @ x[ex].T).max(1)
            keep = (lab >= 0) & ~np.isin(np.arange(len(lab)), ex)
            rec.append((score[keep & (lab == ci)] >= sigma).mean())
            fp.append((score[keep & (lab != ci)] >= sigma).mean())
        m = ls == ci
        report["classes"][cls] = {
            "patches": int(m.sum()),
            "within": float(sim[np.ix_(m, m)][~np.eye(m.sum(), dtype=bool)].mean()),
            "to_others": float(sim[np.ix_(m, ~m)].mean()),
            f"top{k}": float((ls[top[m]] == ci).mean()),
            "oneshot_recall": float(np.mean(rec)),
            "oneshot_false_pos": float(np.mean(fp)),
        }
        recalls.append(np.mean(rec))
        fps.append(np.mean(fp))
    report[f"oneshot_recall@{sigma}"] = float(np.mean(recalls))
    report[f"oneshot_false_pos@{sigma}"] = float(np.mean(fps))
    return report


def procedural_check(model_path, mosaics=4, seed=99, k=10):
    """The same statistics on held-out procedural mosaics: each 3×3 tile is its own texture."""
    from descriptor import procedural_mosaic

    rng = np.random.default_rng(seed)  # not the calibration's seed
    images = np.stack([procedural_mosaic(rng) for _ in range(mosaics)]).astype(np.float32)
    tokens, _ = patch_tokens(model_path, images)
    edges = np.array([round(j * SIDE / 3) for j in range(4)])
    tile = np.searchsorted(edges, np.arange(SIDE), side="right") - 1
    per_image = (tile[:, None] * 3 + tile[None, :]).reshape(-1)
    labels = np.stack([per_image + 9 * i for i in range(mosaics)])
    x = tokens.reshape(-1, tokens.shape[-1]).astype(np.float64)
    x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    lab = labels.reshape(-1)
    sim = x @ x.T
    p = SIDE * SIDE
    img = np.repeat(np.arange(mosaics), p)
    row, col = np.tile(np.arange(p) // SIDE, mosaics), np.tile(np.arange(p) % SIDE, mosaics)
    touching = (img[:, None] == img[None]) & (np.abs(row[:, None] - row[None]) <= 1) \
        & (np.abs(col[:, None] - col[None]) <= 1)
    same = (lab[:, None] == lab[None]) & ~touching
    top = np.argsort(-np.where(touching, -np.inf, sim), axis=1)[:, :k]
    return {"procedural_within": float(sim[same].mean()),
            "procedural_across": float(sim[lab[:, None] != lab[None]].mean()),
            f"procedural_top{k}": float((lab[top] == lab[:, None]).mean())}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=os.path.join(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__))), "assets", "descriptor.onnx"))
    ap.add_argument("--photos", default=PHOTOS)
    ap.add_argument("--threads", type=int, default=0, help="intra-op threads (0: onnxruntime's default)")
    ap.add_argument("--json", help="write the report here")
    args = ap.parse_args()
    try:
        from descriptor import load_photo
        paths = sorted(glob.glob(os.path.join(args.photos, "*.jpg")))
        names = [os.path.basename(p) for p in paths]
        if not paths:
            sys.exit(f"no *.jpg in {args.photos}")
        images = np.stack([load_photo(p) for p in paths]).astype(np.float32)
    except ImportError as e:
        sys.exit(f"eval_descriptor.py needs Pillow and onnxruntime ({e})")
    classes, labels = label_grid(names)
    tokens, times = patch_tokens(args.model, images, args.threads)
    report = evaluate(tokens, classes, labels)
    report["model"] = args.model
    report["dim"] = int(tokens.shape[-1])
    report["ms_per_image_518"] = 1000 * float(np.median(times))
    report.update(procedural_check(args.model))
    for key, value in report.items():
        if key != "classes":
            print(f"{key:26s} {value:.3f}" if isinstance(value, float) else f"{key:26s} {value}")
    for cls, r in report["classes"].items():
        print(f"  {cls:18s} " + " ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                       for k, v in r.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
