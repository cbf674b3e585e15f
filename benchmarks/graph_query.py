"""Correspondence-query speed of the motion-graph snippet index (thesis 6.1.2; the thesis's
exact linear search took 70 ms at 13,440 vertices).

Snippets (s = 7, 588 values each) come from the ground truth of the three CMU sessions
(retargeted at 25 Hz by benchmarks/activity_eval.py, ~2,000 snippets) and are multiplied up to
the requested sizes with variations a bigger training set would hold: body sizes from 0.85 to
1.15 (scaled joint positions), left-right mirroring, and 1 cm Gaussian noise per joint.  For
every size: index build time, the time of one exact nearest-neighbour query (k = 1) and of one
eps_sn = 5 cm radius query (median of 200 queries: held-out snippets with 1 cm noise), peak
memory of the snippet store, and a brute-force check of 20 queries.

Usage: python benchmarks/graph_query.py [--sizes 10000 100000 1000000]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _results import write_summary

from torchmocap.body import BodyModel
from torchmocap.motion.index import SnippetIndex, brute_force_distances
from torchmocap.motion.snippets import load_joint_track, track_snippets

OUT = Path(__file__).resolve().parent / "results" / "graph_query"
GT = Path(__file__).resolve().parent / "results" / "activity" / "gt"


def base_snippets() -> np.ndarray:
    paths = sorted(GT.glob("*.npz"))
    if not paths:
        raise SystemExit(f"no ground-truth pose files in {GT}: run benchmarks/activity_eval.py first")
    return np.concatenate([track_snippets(load_joint_track(p))[1] for p in paths])


def mirror_permutation() -> np.ndarray:
    names = list(BodyModel().tables.part_names)
    swap = {n: n[:-1] + ("R" if n[-1] == "L" else "L") if n[-1] in "LR" and n[:-1] + "R" in names else n for n in names}
    return np.array([names.index(swap[n]) for n in names])


def augmented(base: np.ndarray, n: int, rng) -> np.ndarray:
    """``(n, d)`` float32 snippets: scaled, mirrored and jittered copies of ``base``."""
    perm = mirror_permutation()
    b = base.reshape(len(base), -1, 28, 3)
    out = np.empty((n, base.shape[1]), np.float32)
    for start in range(0, n, 50_000):
        m = min(50_000, n - start)
        src = b[rng.integers(0, len(b), m)].copy()
        flip = rng.random(m) < 0.5
        src[flip] = src[flip][:, :, perm] * np.array([1.0, 1.0, -1.0])   # mirror left-right (pelvis b = lateral)
        src *= rng.uniform(0.85, 1.15, (m, 1, 1, 1))
        src += rng.normal(0, 0.01 / np.sqrt(3), src.shape)
        out[start:start + m] = src.reshape(m, -1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", type=int, default=[10_000, 100_000])
    ap.add_argument("--pivots", type=int, default=40, help="pivot snippets of the index (default: %(default)s)")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    base = base_snippets()
    held = rng.permutation(len(base))
    test, train = base[held[:200]], base[held[200:]]
    queries = test + rng.normal(0, 0.01 / np.sqrt(3), test.shape).astype(np.float32)
    rows = []
    for n in args.sizes:
        X = augmented(train, n, rng)
        ix = SnippetIndex(X.shape[1], pivots=args.pivots)
        t0 = time.perf_counter()
        ix.add(X, rebuild=False)
        ix.rebuild()
        build = time.perf_counter() - t0
        ix.kneighbors(queries[:1], 1)
        tk, tr, hits = [], [], []
        for q in queries:
            t0 = time.perf_counter()
            d, i = ix.kneighbors(q, 1)
            tk.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            idx, _ = ix.radius(q, 0.05)
            tr.append(time.perf_counter() - t0)
            hits.append(len(idx))
        ref = brute_force_distances(queries[:20], ix.data)
        exact = bool(np.allclose(ix.kneighbors(queries[:20], 1)[0][:, 0], ref.min(1)))
        row = {"vertices": n, "build_s": build, "knn_ms_median": 1e3 * float(np.median(tk)),
               "knn_ms_p90": 1e3 * float(np.percentile(tk, 90)), "radius_ms_median": 1e3 * float(np.median(tr)),
               "radius_hits_median": float(np.median(hits)), "exact_on_20": exact,
               "store_mb": ix.data.nbytes / 2 ** 20}
        rows.append(row)
        print(json.dumps(row), flush=True)
    lines = ["# Snippet index: exact eq 6.5 queries (pivot table in a KD-tree + brute-force buffer)", "",
             f"{len(base)} real snippets from {', '.join(p.stem for p in sorted(GT.glob('*.npz')))} "
             "(25 Hz, s = 7), multiplied up by body size, mirroring and 1 cm noise", "",
             "| vertices | build (s) | 1-NN query median (ms) | p90 (ms) | 5 cm radius query (ms) | "
             "radius hits | exact (20 brute-force checks) | snippet store (MB) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['vertices']:,} | {r['build_s']:.1f} | {r['knn_ms_median']:.2f} | {r['knn_ms_p90']:.2f} | "
                     f"{r['radius_ms_median']:.2f} | {r['radius_hits_median']:.0f} | {r['exact_on_20']} | "
                     f"{r['store_mb']:.0f} |")
    write_summary(OUT, lines, rows)


if __name__ == "__main__":
    main()
