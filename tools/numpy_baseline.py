#!/usr/bin/env python3
"""numpy baseline for `reefscout bench`: the same shapes, timed as numpy would do the
fused scoring — `s = x @ q.T`, the per-class max over each class's columns, the
threshold, and the argmax — so the engines' GFLOP/s can be compared within one run.

GFLOP/s counts 2·N·M·d per pass, like the bench. Inputs are random with the same sizes
(values do not change BLAS speed). With --json - it prints the records as a JSON list.
"""
import argparse
import json
import platform
import sys
import time

DEFAULT_SHAPES = [
    {"name": "vits-m25", "images": 4, "side": 37, "dim": 384, "target": 5, "context": 20},
    {"name": "vits-m225", "images": 4, "side": 37, "dim": 384, "target": 25, "context": 200},
    {"name": "vitb-m25", "images": 4, "side": 37, "dim": 768, "target": 5, "context": 20},
    {"name": "vitb-m200", "images": 4, "side": 37, "dim": 768, "target": 5, "context": 195},
    {"name": "vitb-m225", "images": 4, "side": 37, "dim": 768, "target": 25, "context": 200},
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes-json", help="shapes as the bench's JSON list (default: its table)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--json", help="write records as JSON here ('-' for stdout)")
    args = ap.parse_args()
    try:
        import numpy as np
    except ImportError:
        sys.exit("numpy is not installed (pip install numpy)")
    shapes = json.loads(args.shapes_json) if args.shapes_json else DEFAULT_SHAPES
    rng = np.random.default_rng(42)
    sigma = np.array([0.3, 0.1], dtype=np.float32)
    records = []
    for s in shapes:
        p = s["side"] * s["side"]
        n, d, mt, mc = s["images"] * p, s["dim"], s["target"], s["context"]
        m = mt + mc
        x = rng.standard_normal((s["images"], p, d), dtype=np.float32)
        inv = (1.0 / np.linalg.norm(x, axis=2)).astype(np.float32)
        q = rng.standard_normal((s["images"], m, d), dtype=np.float32)
        q /= np.linalg.norm(q, axis=2, keepdims=True)

        def one_pass():
            out = []
            for i in range(s["images"]):
                sc = x[i] @ q[i].T  # [P, M]
                per = np.stack([sc[:, :mt].max(axis=1), sc[:, mt:].max(axis=1)], axis=1)
                per *= inv[i][:, None]
                t = np.where(per >= sigma, per, 0.0)
                cls = np.where(t.max(axis=1) > 0, t.argmax(axis=1) + 1, 0)
                out.append(np.bincount(cls, minlength=3))
            return out

        one_pass()
        times = []
        for _ in range(max(1, args.reps)):
            t0 = time.perf_counter()
            one_pass()
            times.append(time.perf_counter() - t0)
        sec = sorted(times)[len(times) // 2]
        records.append({
            "backend": "numpy",
            "adapter": f"numpy {np.__version__} ({platform.machine()})",
            "shape": s["name"],
            "images": s["images"],
            "patches": n,
            "d": d,
            "exemplars": m,
            "seconds": sec,
            "gflops": 2.0 * n * m * d / sec / 1e9,
            "patches_per_s": n / sec,
        })
    if args.json == "-":
        json.dump(records, sys.stdout)
        print()
        return
    if args.json:
        with open(args.json, "w") as f:
            json.dump(records, f, indent=2)
    for r in records:
        print(f"{r['shape']:<10} numpy  N={r['patches']} d={r['d']} M={r['exemplars']} "
              f"{r['seconds'] * 1e3:8.2f} ms {r['gflops']:7.1f} GFLOP/s")


if __name__ == "__main__":
    main()
