"""Train a snippet model from pose sequences and compare it with its motion-graph counterpart.

  python -m training.train next_pose --train A.npz [B.npz ...] --test C.npz --out checkpoints/N.pt
  python -m training.train activity --train A.npz ... --labels LA.csv ... --test C.npz \
      --test-labels LC.csv --out checkpoints/N.pt

Pose files are anything :func:`torchmocap.motion.snippets.load_joint_track` reads (a track's
``poses.npz``, our BVH, TUM ``poses.csv``); labels as for ``torchmocap learn`` (TUM
``labels.csv`` or ``frame,label`` files at ``--label-fps``).  Hyper-parameters come from
``configs/training/<kind>.yaml``.  Writes the checkpoint, and next to it a card (``.md``) with
the data, the metrics on the test file, the graph counterpart's metrics and this command.

Graph counterparts on the same split: for next_pose, the successor of the nearest training
snippet (the graph's informed prediction, eq 6.11 being the identity in the snippet frame), and
that successor's motion added to the test snippet's newest pose, next to the "nothing moves"
baseline (the MLP predicts that motion too); for activity, :class:`torchmocap.recognize.activity.ActivityRecognizer` (nearest snippet, HMM).
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np
import torch

from torchmocap.api import read_track_labels
from torchmocap.config import config_dir, load_yaml
from torchmocap.motion.index import SnippetIndex
from torchmocap.motion.neural import newest_pose, next_pose_pairs, save_checkpoint
from torchmocap.motion.snippets import load_joint_track, track_snippets
from torchmocap.recognize.activity import UNKNOWN, ActivityRecognizer

from .modules import fit_mlp

#: snippet frame of each model: that of its graph counterpart (the tracker's motion graph for
#: next_pose, the activity recognizer for activity; see torchmocap/motion/snippets.py)
FRAME = {"next_pose": "pelvis", "activity": ActivityRecognizer().frame}


def _joint_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(1000 * np.linalg.norm((a - b).reshape(len(a), -1, 3), axis=-1).mean())


def next_pose(args, cfg) -> tuple[object, dict]:
    train = [next_pose_pairs(load_joint_track(p)) for p in args.train]
    X, y = np.concatenate([t[0] for t in train]), np.concatenate([t[1] for t in train])
    Xt, yt = next_pose_pairs(load_joint_track(args.test))
    model = fit_mlp("next_pose", X, y - newest_pose(X), y.shape[1], cfg, progress=args.progress)
    with torch.no_grad():
        pred = newest_pose(Xt) + model(torch.as_tensor(Xt)).numpy()
    ix = SnippetIndex(X.shape[1])
    ix.add(X)
    _, nn = ix.kneighbors(Xt, 1)
    v = nn[:, 0]
    metrics = {"train_pairs": len(X), "test_pairs": len(Xt), "mlp_next_pose_error_mm": _joint_mm(pred, yt),
               "graph_successor_error_mm": _joint_mm(y[v], yt),
               "graph_successor_motion_error_mm": _joint_mm(newest_pose(Xt) + y[v] - newest_pose(X[v]), yt),
               "constant_pose_error_mm": _joint_mm(newest_pose(Xt), yt)}
    return model, metrics


def activity(args, cfg) -> tuple[object, dict]:
    if not args.labels or len(args.labels) != len(args.train) or not args.test_labels:
        sys.exit("activity needs --labels (one per --train file) and --test-labels")
    tracks = [load_joint_track(p) for p in args.train]
    labels = [read_track_labels(lp, len(t), t.fps, label_fps=args.label_fps)["label"] for t, lp in zip(tracks, args.labels)]
    test = load_joint_track(args.test)
    truth = read_track_labels(args.test_labels, len(test), test.fps, label_fps=args.label_fps)["label"]
    classes = sorted(str(c) for c in set(np.concatenate(labels)))
    X, y = [], []
    for t, lab in zip(tracks, labels):
        _, sn, fv = track_snippets(t, frame=FRAME["activity"])
        X.append(sn[fv])
        y.append(np.searchsorted(classes, lab))
    X, y = np.concatenate(X), np.concatenate(y)
    model = fit_mlp("activity", X, y, len(classes), cfg, progress=args.progress)
    _, sn, fv = track_snippets(test, frame=FRAME["activity"])
    with torch.no_grad():
        pred = np.array(classes)[model(torch.as_tensor(sn[fv])).argmax(1).numpy()]
    known = np.isin(truth, classes)
    rec = ActivityRecognizer().fit(tracks, labels)
    graph_pred = rec.predict(test)
    graph_nn = ActivityRecognizer(smoothing="none", relax=1e9).fit(tracks, labels).predict(test)
    target = np.where(known, truth, UNKNOWN)
    metrics = {"classes": classes, "train_frames": len(X), "test_frames": len(truth),
               "mlp_known_class_accuracy": float((pred[known] == truth[known]).mean()),
               "mlp_accuracy": float((pred == target).mean()),
               "graph_nearest_known_class_accuracy": float((graph_nn[known] == truth[known]).mean()),
               "graph_recognizer_known_class_accuracy": float((graph_pred[known] == truth[known]).mean()),
               "graph_recognizer_accuracy": float((graph_pred == target).mean())}
    return model, metrics


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("kind", choices=["next_pose", "activity"])
    ap.add_argument("--train", nargs="+", required=True, help="training pose files")
    ap.add_argument("--labels", nargs="+", help="activity: one label file per training file")
    ap.add_argument("--test", required=True, help="test pose file")
    ap.add_argument("--test-labels", help="activity: labels of the test file")
    ap.add_argument("--label-fps", type=float, default=120.0, help="frame rate of frame,label files (default: %(default)s)")
    ap.add_argument("--config", help="hyper-parameters (default: configs/training/<kind>.yaml)")
    ap.add_argument("--out", required=True, help="checkpoint to write (.pt); a .md card is written next to it")
    ap.add_argument("--progress", action="store_true", help="show Lightning's progress bar")
    args = ap.parse_args(argv)
    cfg = load_yaml(args.config or config_dir() / "training" / f"{args.kind}.yaml")
    model, metrics = (next_pose if args.kind == "next_pose" else activity)(args, cfg)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"config": cfg, "metrics": metrics, "train": [str(p) for p in args.train], "test": str(args.test),
            "snippet_frame": FRAME[args.kind]}
    if args.kind == "activity":
        meta["classes"] = metrics["classes"]
    save_checkpoint(out, model, args.kind, meta)
    command = "python -m training.train " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    lines = [f"# {out.name}: {args.kind} snippet MLP", "", f"- data: train {', '.join(map(str, args.train))}; "
             f"test {args.test}", f"- hyper-parameters: {cfg}", f"- made by: `{command}`", "", "| metric | value |",
             "|---|---|"] + [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in metrics.items()]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
