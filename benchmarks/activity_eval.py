"""Activity recognition on the CMU exercise sessions with the mocap6 labels (thesis 6.2.3).

Sessions 13_29, 13_30 (subject 13) and 14_14 (subject 14) of ../shared/data/cmu are
retargeted to our body at 25 Hz (whole sessions; cached as native pose files), labelled from
../shared/data/mocap6, and recognised with :class:`torchmocap.recognize.ActivityRecognizer`:

  same subject    train 13_29          -> test 13_30
  cross subject   train 13_29 + 13_30  -> test 14_14

each on ground-truth joints and, with --tracked, on the BIHS-tracked output of synthetic
scenes of the sessions (3 circle cameras, 384x288, noise-free, started from the ground truth of
the first frame): trained on the tracked training sessions and tested on the tracked test
session (the self-training setting: models learned from the tracker's own output).  Test frames of classes absent from training count as correct
when they come out `unknown`.  Writes benchmarks/results/activity/{summary.md, summary.json,
confusion_*.png}.

Each split is recognised with both distances of the recognizer (``features``: eq 6.5 on the raw
snippets, and the motion features) over a few unknown thresholds around each one's default.

Usage: python benchmarks/activity_eval.py [--tracked] [--smoothing hmm none] [--features snippet motion]
       [--relax R ...]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _results import complete, write_summary

from torchmocap import api
from torchmocap.io.poses import PoseSequence, save_pose_sequence
from torchmocap.motion.snippets import load_joint_track
from torchmocap.recognize.activity import ActivityRecognizer
from torchmocap.recognize.report import classification_report, plot_confusion

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
OUT = Path(__file__).resolve().parent / "results" / "activity"
FPS = 25.0
#: unknown thresholds (eps_sn) tried per kind of features unless --relax is given
RELAX = {"snippet": [2.0, 3.0], "motion": [0.9, 1.0, 1.1]}
SPLITS = {"same subject": (["13_29"], "13_30"), "cross subject": (["13_29", "13_30"], "14_14")}


def ground_truth(session: str) -> Path:
    """Native pose file of the whole session at 25 Hz (retargeted once, then cached)."""
    path = OUT / "gt" / f"{session}.npz"
    if not path.exists():
        from torchmocap.sim.motion import mocap_motion
        path.parent.mkdir(parents=True, exist_ok=True)
        m = mocap_motion(DATA / "cmu" / f"{session}.amc", FPS)
        save_pose_sequence(path, PoseSequence(m.poses, m.lengths, FPS))
    return path


def scene(session: str) -> Path:
    """Synthetic scene of the whole session (3 circle cameras, 384x288, tracking set; cached)."""
    path = OUT / "scenes" / session
    if not complete(path):
        api.make_scene(path, source=DATA / "cmu" / f"{session}.amc", fps=FPS, dof_set="tracking",
                       resume=True, sheet=False)
    return path


def tracked(session: str) -> Path:
    """BIHS-tracked poses of the session's synthetic scene."""
    out = OUT / "tracked" / session
    if not complete(out, "track.json"):
        api.track_dataset(scene(session), out, preset="bihs", resume=True)
    return out / "poses.npz"


def labels(session: str, n: int) -> np.ndarray:
    """The mocap6 labels of the session's first n frames at 25 Hz."""
    return api.read_track_labels(DATA / "mocap6" / f"{session}_labels.csv", n, FPS)["label"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tracked", action="store_true", help="also test on tracked synthetic scenes (slow)")
    ap.add_argument("--smoothing", nargs="+", default=["hmm", "none"], choices=["hmm", "none"])
    ap.add_argument("--features", nargs="+", default=["snippet", "motion"], choices=["snippet", "motion"],
                    help="recognition distances to compare (default: both)")
    ap.add_argument("--relax", nargs="+", type=float,
                    help=f"unknown thresholds in units of eps_sn (default per features: {RELAX})")
    args = ap.parse_args()
    if not (DATA / "cmu" / "13_29.amc").exists() or not (DATA / "mocap6").exists():
        sys.exit(f"{DATA}/cmu and {DATA}/mocap6 are needed for this experiment")
    OUT.mkdir(parents=True, exist_ok=True)
    tracks = {s: load_joint_track(ground_truth(s)) for s in ("13_29", "13_30", "14_14")}
    truth = {s: labels(s, len(t)) for s, t in tracks.items()}
    rows = []
    sources = {"ground truth": tracks}
    if args.tracked:
        sources["tracked"] = {s: load_joint_track(tracked(s)) for s in tracks}
    for split, (train, test) in SPLITS.items():
        for smoothing, features in [(m, f) for m in args.smoothing for f in args.features]:
            for relax in args.relax or RELAX[features]:
                for kind, src in sources.items():
                    rec = ActivityRecognizer(smoothing=smoothing, relax=relax, features=features).fit(
                        [src[s] for s in train], [truth[s] for s in train])
                    track = src[test]
                    pred = rec.predict(track)
                    rep = classification_report(truth[test], pred, rec.classes_())
                    tag = f"{split.replace(' ', '_')}_{kind.replace(' ', '_')}_{features}_{smoothing}_relax{relax:g}"
                    desc = (f"{split}: train {'+'.join(train)}, test {test} ({kind}), {features} features, "
                            f"{smoothing}, relax {relax:g}")
                    plot_confusion(OUT / f"confusion_{tag}.png", rep, desc)
                    rows.append({"split": split, "train": train, "test": test, "input": kind, "relax": relax,
                                 "features": features,
                                 "smoothing": smoothing, "vertices": len(rec.graph_), **rep.summary()})
                    print(f"{desc}: accuracy {100 * rep.accuracy:5.1f} %, known classes "
                          f"{100 * rep.known_accuracy:5.1f} %, absent -> unknown {100 * rep.absent_as_unknown:5.1f} %",
                          flush=True)
                    (OUT / f"report_{tag}.md").write_text(rep.markdown(desc) + "\n")
    lines = ["# Activity recognition, CMU sessions with mocap6 labels, 25 Hz", "",
             "| split | train -> test | input | features | smoothing | relax | graph vertices | frame accuracy | "
             "known-class accuracy | absent classes -> unknown |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        absent = "-" if r["absent_frames"] == 0 else f"{100 * r['absent_as_unknown']:.1f} %"
        lines.append(f"| {r['split']} | {'+'.join(r['train'])} -> {r['test']} | {r['input']} | {r['features']} | "
                     f"{r['smoothing']} | {r['relax']:g} | "
                     f"{r['vertices']} | {100 * r['accuracy']:.1f} % | {100 * r['known_accuracy']:.1f} % | {absent} |")
    write_summary(OUT, lines, rows)


if __name__ == "__main__":
    main()
