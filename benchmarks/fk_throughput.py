"""Forward-kinematics throughput and mocap parse times (issue targets: >= 1,000,000 poses/s
for the tracking d.o.f. set, float32, batch 10^4, on the 2-core CPU; parsing ~1 s).

Usage: python benchmarks/fk_throughput.py [--batch 10000] [--repeats 20]
Reports medians over the repeats.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch
from _timing import median_time

from torchmocap.body import BodyModel, PoseSpace, load_dof_set
from torchmocap.body.kinematics_fast import FastKinematics

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    model = BodyModel()
    g = torch.Generator().manual_seed(0)
    print(f"torch threads: {torch.get_num_threads()}")
    for name in ("tracking", "full"):
        sp = PoseSpace(model.tables, load_dof_set(model.tables, name))
        lo = torch.where(torch.isinf(sp.lower), -1.0, sp.lower)
        hi = torch.where(torch.isinf(sp.upper), 1.0, sp.upper)
        x = (lo + (hi - lo) * torch.rand(args.batch, sp.dim, generator=g, dtype=torch.float64)).float()
        fk = FastKinematics(model, sp)
        out = fk(x)
        xa = x.numpy()
        t = median_time(lambda: fk(xa, out), args.repeats)
        print(f"fused numba FK, {name:8s} ({sp.dim} dof), float32, batch {args.batch}: "
              f"{args.batch / t:,.0f} poses/s")
        m32 = BodyModel().float()
        full = sp.to_full(x.double()).float()
        t = median_time(lambda: m32(full), max(3, args.repeats // 4))
        print(f"torch level-by-level FK, {name:8s}, float32, batch {args.batch}: {args.batch / t:,.0f} poses/s")
    if DATA.exists():
        from torchmocap.io.asf_amc import read_amc, read_asf
        from torchmocap.io.bvh import read_bvh
        asf = read_asf(DATA / "13.asf")
        t = median_time(lambda: read_amc(DATA / "13_29.amc", asf), 5)
        print(f"parse 13_29.amc (4592 frames): {t:.3f} s")
        t = median_time(lambda: read_bvh(DATA / "10_01.bvh"), 5)
        print(f"parse 10_01.bvh (802 frames): {t:.3f} s")
    else:
        print(f"skip parse timings: {DATA} not found")


if __name__ == "__main__":
    main()
