"""`torchmocap kitchen` on the three CMU sessions written in the TUM-kitchen layout.

The retargeted ground truth of 13_29, 13_30 and 14_14 (25 Hz, cached by
benchmarks/activity_eval.py) is exported as ``<session>/poses.csv`` with the mocap6 labels as
``<session>/labels.csv`` (one stream, ``activity``), then evaluated leave-one-sequence-out on a
Dask LocalCluster of 2 workers.  Writes benchmarks/results/kitchen_cmu/{data,report}/.

Usage: python benchmarks/kitchen_cmu.py [--engine dask|local]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from torchmocap.io.kitchen import write_kitchen_labels
from torchmocap.io.poses import export_kitchen_csv, load_pose_sequence
from torchmocap.recognize.kitchen import run_kitchen

sys.path.insert(0, str(Path(__file__).resolve().parent))
from activity_eval import ground_truth, labels  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "kitchen_cmu"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", choices=["dask", "local"], default="dask")
    args = ap.parse_args()
    for s in ("13_29", "13_30", "14_14"):
        d = OUT / "data" / s
        if not (d / "labels.csv").exists():
            d.mkdir(parents=True, exist_ok=True)
            seq = load_pose_sequence(ground_truth(s))
            export_kitchen_csv(d / "poses.csv", seq.model(), seq.poses, seq.fps)
            write_kitchen_labels(d / "labels.csv", np.arange(len(seq.poses)), {"activity": list(labels(s, len(seq.poses)))})
    summary = run_kitchen(OUT / "data", OUT / "report", engine=args.engine, workers=2)
    for s, v in summary["streams"].items():
        print(f"stream {s}: {100 * v['accuracy']:.1f} % over {v['frames']} frames; per sequence "
              + ", ".join(f"{k} {100 * a:.1f} %" for k, a in v["per_sequence_accuracy"].items()))
    print(f"wrote {OUT / 'report' / 'report.md'}")


if __name__ == "__main__":
    main()
