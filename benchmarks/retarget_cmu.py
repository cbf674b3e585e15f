"""Retargeting residuals on the CMU files of ../shared/data/cmu (issue: mean <= 20 mm).

Usage: python benchmarks/retarget_cmu.py [--stride 4] [--out benchmarks/results]
Writes one residual table per file and prints a summary.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from torchmocap.retarget.fit import load_correspondence, retarget
from torchmocap.retarget.sources import load_source

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stride", type=int, default=4, help="use every n-th frame (default 4: 120 -> 30 Hz)")
    ap.add_argument("--out", default="benchmarks/results", help="folder for the residual tables")
    ap.add_argument("--files", nargs="*", default=["13_29.amc", "14_14.amc", "10_01.bvh"])
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.files:
        path = DATA / name
        if not path.exists():
            print(f"skip {name}: {path} not found")
            continue
        t0 = time.perf_counter()
        src = load_source(path, stride=args.stride)
        res = retarget(src.positions, src.names, load_correspondence(src.correspondence), progress=False)
        dt = time.perf_counter() - t0
        (out / f"retarget_{path.stem}.txt").write_text(res.report() + "\n")
        r = res.residuals * 1000
        print(f"{name}: {len(src.positions)} frames, mean residual {r.mean():.1f} mm, "
              f"median frame max {r.max(1).values.median():.1f} mm, max {r.max():.1f} mm, {dt:.0f} s")


if __name__ == "__main__":
    main()
