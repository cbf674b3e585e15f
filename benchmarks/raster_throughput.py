"""Throughput of the whole scoring path: reduced pose vectors -> forward kinematics ->
projection -> rasterised XOR shape error, for the full outer body (24 ellipsoids).

Issue targets (3 cameras, batch 10^4, the 2-core CPU): >= 100,000 particle evaluations/s at
384x288 and >= 300,000/s at 192x144 (one evaluation = one particle scored in all cameras).

Workload: the built-in motion's frame 10 rendered as the foreground; particles are that pose
plus Gaussian noise (0.05 rad on every angle, 0.05 m on the translation) in the 41-d.o.f.
tracking set; circle rig at 4 m, 50 deg horizontal field of view (the body is ~63 % of the
image height).  Every figure is the median of --repeats runs.  Results go to
benchmarks/results/raster_throughput.{json,md,png}.

Usage: python benchmarks/raster_throughput.py [--repeats 15] [--quick]
"""
from __future__ import annotations

import argparse
import json
import resource
from pathlib import Path

import torch
from _timing import median_time

from torchmocap.body import BodyModel, PoseSpace, load_dof_set
from torchmocap.body.kinematics_fast import FastKinematics
from torchmocap.body.outer import OuterShape
from torchmocap.cameras.rigs import circle_rig
from torchmocap.render.silhouette import SilhouetteRenderer
from torchmocap.sim.motion import builtin_motion

OUT = Path(__file__).resolve().parent / "results"


class Workload:
    def __init__(self, model, space, ell, template, n_particles, n_cameras, size, seed=0):
        self.fk = FastKinematics(model, space, template)
        self.renderer = SilhouetteRenderer(circle_rig(n_cameras, size=size), ell)
        x0 = space.from_full(template[None])
        g = torch.Generator().manual_seed(seed)
        noise = 0.05 * torch.randn(n_particles, space.dim, generator=g, dtype=torch.float64)
        self.x = (x0 + noise).float().numpy()
        truth = self.renderer.render(model(template[None]))[0]
        self.obs = self.renderer.observe([truth[c, :h, :w].numpy()
                                          for c, (w, h) in enumerate(self.renderer.sizes)])

    def fused(self):
        return self.renderer.score_poses(self.x, self.fk, self.obs)

    def separate(self):
        return self.renderer.score(self.fk(self.x), self.obs)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--quick", action="store_true", help="only the two target configurations")
    args = ap.parse_args()
    model = BodyModel()
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    ell = OuterShape(model.tables).primitives(model.lengths)
    template = builtin_motion(model, 20)[10]
    results = {"threads": torch.get_num_threads(), "ellipsoids": len(ell.names), "rows": []}

    def measure(kind, n, c, size, extra=None):
        w = Workload(model, space, ell, template, n, c, size)
        t = median_time(w.fused, args.repeats)
        row = {"sweep": kind, "particles": n, "cameras": c, "width": size[0], "height": size[1],
               "seconds": t, "evals_per_s": n / t, "peak_rss_mb": peak_rss_mb(), **(extra or {})}
        if kind == "target":
            ts = median_time(w.separate, args.repeats)
            row["separate_fk_then_score_evals_per_s"] = n / ts
        results["rows"].append(row)
        print(f"{kind:10s} N={n:>6d} C={c} {size[0]:>4d}x{size[1]:<4d} {t * 1000:8.1f} ms "
              f"{n / t:>10,.0f} evals/s  peak RSS {row['peak_rss_mb']:.0f} MB", flush=True)
        return w

    for size in ((384, 288), (192, 144)):
        w = measure("target", 10_000, 3, size)
        # torch reference on a small batch, per evaluation
        ref = SilhouetteRenderer(w.renderer.cameras, ell, backend="torch")
        xs = w.x[:64]
        t_ref = median_time(lambda: ref.score_poses(xs, w.fk, w.obs), 3) / len(xs)
        t_fast = results["rows"][-1]["seconds"] / 10_000
        results["rows"][-1]["torch_reference_evals_per_s"] = 1 / t_ref
        results["rows"][-1]["speedup_over_torch"] = t_ref / t_fast
        print(f"           torch reference {1 / t_ref:,.0f} evals/s -> fast kernel speed-up {t_ref / t_fast:,.0f}x")
    if not args.quick:
        for size in ((96, 72), (192, 144), (384, 288), (640, 480), (1280, 720), (1920, 1080)):
            measure("resolution", 10_000, 3, size)
        for n in (100, 1_000, 10_000, 100_000):
            measure("particles", n, 3, (384, 288))
        for c in range(1, 9):
            measure("cameras", 10_000, c, (384, 288))
    OUT.mkdir(exist_ok=True)
    (OUT / "raster_throughput.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["| sweep | particles | cameras | image | ms | evals/s | peak RSS MB |", "|---|---|---|---|---|---|---|"]
    for r in results["rows"]:
        lines.append(f"| {r['sweep']} | {r['particles']} | {r['cameras']} | {r['width']}x{r['height']} | "
                     f"{r['seconds'] * 1000:.1f} | {r['evals_per_s']:,.0f} | {r['peak_rss_mb']:.0f} |")
    (OUT / "raster_throughput.md").write_text("\n".join(lines) + "\n")
    if not args.quick:
        plot(results)
    print(f"wrote {OUT / 'raster_throughput.json'} and .md")


def plot(results) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = results["rows"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, sweep, key, label in ((axes[0], "resolution", "pixels", "image pixels"),
                                  (axes[1], "particles", "particles", "particles"),
                                  (axes[2], "cameras", "cameras", "cameras")):
        rs = [r for r in rows if r["sweep"] == sweep]
        xs = [r["width"] * r["height"] if key == "pixels" else r[key] for r in rs]
        ax.plot(xs, [r["seconds"] * 1e6 / r["particles"] for r in rs], "o-")
        ax.set_xlabel(label)
        ax.set_ylabel("us per particle evaluation")
        if sweep != "cameras":
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
    fig.suptitle("fused scoring path, full outer body (medians)")
    fig.tight_layout()
    fig.savefig(OUT / "raster_throughput.png", dpi=100)


if __name__ == "__main__":
    main()
