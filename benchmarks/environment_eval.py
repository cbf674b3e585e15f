"""The layered environment model's static blocking layers (thesis 5.2, Figs 5.5-5.6) on a
synthetic kitchen-like scene.

Scene: CMU 13_29, 10 s from 20 s, 25 Hz, the `tracking` d.o.f. set, 4 (or --cameras) ceiling-corner
cameras (384x288) of a 6 x 4.5 x 2.8 m room, noise-free masks.  Occluded variant: a kitchen counter
(1.6 x 0.4 x 0.9 m) 0.4 m in front of the subject (centre (0, 0.6, 0.45)), which hides the legs
below the knees in the cameras behind it (two of four, two of three); its image region is
each camera's blocking layer I_B.  Runs BIHS (seed 0,
initialised from the ground truth of the first frame) on

  unoccluded                      the scene without the table
  occluded, blocking layers       the table scene, tracked with I_B (eqs 5.5-5.6)
  occluded, no blocking layers    the same masks tracked without I_B (--no-blocking)

and reports the joint errors.  Issue target: with the environment model the mean joint error
is within 10 mm of the unoccluded scene.  Writes
benchmarks/results/environment/<cameras>cam/{summary.md, summary.json, errors.png}; scenes and
runs are cached (delete them to re-measure).

Usage: python benchmarks/environment_eval.py [--cameras 4]   (1-4 ceiling corners)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _results import complete, write_summary

from torchmocap import api
from torchmocap.evaluate.plots import plot_errors
from torchmocap.sim.motion import mocap_motion
from torchmocap.sim.objects import kitchen_counter
from torchmocap.sim.scene import SceneOptions, write_scene

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT.parent / "shared" / "data" / "cmu" / "13_29.amc"
OUT = Path(__file__).resolve().parent / "results" / "environment"



def scene(name: str, occluders: tuple, cameras: int) -> Path:
    path = OUT / "scenes" / name
    if not complete(path):
        motion = mocap_motion(SOURCE, 25.0, start=20.0, duration=10.0).restricted("tracking")
        write_scene(path, motion, SceneOptions(rig="ceiling", cameras=cameras, occluders=occluders), resume=True)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", type=int, default=4, choices=[1, 2, 3, 4], help="ceiling cameras")
    args = ap.parse_args()
    if not SOURCE.exists():
        sys.exit(f"{SOURCE} not found: this experiment needs the CMU data of ../shared/data/cmu")
    n = args.cameras
    clean, table = scene(f"ceiling{n}", (), n), scene(f"ceiling{n}_counter", (kitchen_counter(),), n)
    runs = [("unoccluded", clean, False), ("occluded, blocking layers", table, False),
            ("occluded, no blocking layers", table, True)]
    rows, curves = [], {}
    for label, sc, ignore in runs:
        out = OUT / f"{n}cam" / label.replace(", ", "_").replace(" ", "_")
        s = api.track_dataset(sc, out, preset="bihs", ignore_blocking=ignore, resume=True)
        e = np.loadtxt(out / "errors.csv", delimiter=",", skiprows=1)
        curves[label] = (e[:, 1], e[:, 2])
        rows.append({"run": label, "frames": s.frames, "seconds_per_frame": s.seconds_per_frame, **s.errors})
    base = rows[0]["mean"]
    lines = ["# Static blocking layers (thesis 5.2) on a kitchen-like ceiling-camera scene", "",
             f"CMU 13_29 20-30 s, {n} ceiling cameras, 384x288, noise-free, BIHS, a counter hiding the lower legs", "",
             "| run | mean joint error (mm) | vs unoccluded | mean of per-frame max | frames max <= 100 mm | s/frame |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['mean']:.1f} | {r['mean'] - base:+.1f} | {r['mean_of_max']:.1f} | "
                     f"{100 * r['frac_max_le_100']:.1f} % | {r['seconds_per_frame']:.3f} |")
    write_summary(OUT / f"{n}cam", lines, rows)
    plot_errors(OUT / f"{n}cam" / "errors.png", curves, 25.0, title="blocking layers: joint errors", log=True)


if __name__ == "__main__":
    main()
