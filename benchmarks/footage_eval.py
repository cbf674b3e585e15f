"""The camera-footage path end to end on synthetic footage: colour frames -> `segment` -> `track`.

Footage: the first 100 frames (4 s) of the cached 13_29 20-30 s scene of
benchmarks/tracking_eval.py (3 circle cameras, 384x288, 25 Hz), painted as colour video: a
smooth random background texture per camera, the subject's silhouette in a shaded clothing
colour, a darker cast shadow on the floor beside the feet, and camera noise (sigma 3 grey
levels) on every frame; plus 30 frames of the empty scene per camera.  All as PNG folders.

Runs `torchmocap segment` (codebook model learned from the empty-scene frames, shadow
suppression on), compares the masks with the scene's true masks (IoU), then tracks the masks
with BIHS (seed 0, started from the ground-truth pose of frame 0, the scene's body) and reports
the joint errors against the ground truth, next to the same tracker on the true masks.

Writes benchmarks/results/footage/{summary.md, summary.json} and
segmented_footage/overlay_footage.mp4 (the tracked model over the footage); footage and runs
are cached there.

Usage: python benchmarks/footage_eval.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import torch
from _results import write_summary

from torchmocap import api
from torchmocap.body import BodyModel
from torchmocap.evaluate.metrics import joint_errors, summarise
from torchmocap.io.masks import open_dataset
from torchmocap.io.poses import PoseSequence, save_pose_sequence
from torchmocap.segment.overlay import footage_overlay

HERE = Path(__file__).resolve().parent
SCENE = HERE / "results" / "tracking" / "scenes" / "13_29_20s_10s_3cam"
OUT = HERE / "results" / "footage"
FRAMES, EMPTY = 100, 30


def paint(mask: np.ndarray, bg: np.ndarray, rng: np.random.Generator, shadow: np.ndarray | None) -> np.ndarray:
    img = bg.copy()
    if shadow is not None:
        img[shadow & ~mask] *= 0.55
    if mask.any():
        shade = np.linspace(1.1, 0.8, mask.shape[0])[:, None]        # lighter at the top
        img[mask] = (np.array([60.0, 90.0, 170.0]) * shade.repeat(mask.shape[1], 1)[mask][:, None])
    img += rng.normal(0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def shadow_of(mask: np.ndarray) -> np.ndarray:
    """A floor shadow: the lowest 12 rows of the silhouette, sheared sideways by 25 px."""
    sh = np.zeros_like(mask)
    ys = np.nonzero(mask.any(1))[0]
    if len(ys):
        low = ys.max() - 12
        for y in range(low, ys.max() + 1):
            sh[y] = np.roll(mask[y], 25)
    return sh


def make_footage(data) -> Path:
    root = OUT / "footage"
    if (root / "done").exists():
        return root
    rng = np.random.default_rng(0)
    for c, cam in enumerate(data.cameras):
        w, h = cam.size
        bg = cv2.GaussianBlur(rng.uniform(30, 220, (h, w, 3)).astype(np.float32), (0, 0), 6)
        for sub, n in (("empty", EMPTY), ("video", FRAMES)):
            (root / sub / cam.name).mkdir(parents=True, exist_ok=True)
            for t in range(n):
                if sub == "empty":
                    m, s = np.zeros((h, w), bool), None
                else:
                    m = data.foreground(t)[c]
                    s = shadow_of(m)
                cv2.imwrite(str(root / sub / cam.name / f"{t:04d}.png"), paint(m, bg, rng, s))
    (root / "done").write_text("ok\n")
    return root


def main() -> None:
    if not (SCENE / "scene.json").exists():
        sys.exit(f"{SCENE} not found: run python benchmarks/tracking_eval.py --experiments samplers first")
    data = open_dataset(SCENE)
    foot = make_footage(data)
    names = [c.name for c in data.cameras]
    masks = OUT / "masks"
    api.segment_footage([foot / "video" / n for n in names], SCENE / "cameras.toml", masks,
                        background=[foot / "empty" / n for n in names], learn_frames=EMPTY)
    seg = open_dataset(masks)
    ious = [float((a & b).sum() / max((a | b).sum(), 1)) for t in range(FRAMES)
            for a, b in zip(seg.foreground(t), data.foreground(t))]
    gt = np.load(SCENE / "ground_truth.npz")
    init = OUT / "init.npz"
    save_pose_sequence(init, PoseSequence(torch.as_tensor(gt["poses"][:1]), torch.as_tensor(gt["tracking_lengths"]), 25.0))
    rows = []
    for label, dataset, kw in (("true masks", SCENE, {"init": "dataset"}),
                               ("segmented footage", masks, {"init": str(init), "body": str(init), "fps": 25.0})):
        out = OUT / label.replace(" ", "_")
        s = api.track_dataset(dataset, out, frames=f"0:{FRAMES}", preset="bihs", resume=True, **kw)
        est = np.load(out / "poses.npz")
        model = BodyModel(lengths=torch.as_tensor(est["lengths"]).double())
        e = summarise(joint_errors(model, torch.as_tensor(est["poses"]), torch.as_tensor(gt["joints"][:FRAMES])))
        rows.append({"input": label, "seconds_per_frame": s.seconds_per_frame, **e.as_dict()})
    lines = ["# Camera-footage path on synthetic footage (13_29 20-24 s, 3 cameras, 384x288)", "",
             f"Segmented masks vs true masks: IoU mean {np.mean(ious):.3f}, min {np.min(ious):.3f} "
             f"({len(ious)} camera frames)", "",
             "| tracked input | mean joint error (mm) | mean of per-frame max | frames max <= 100 mm | s/frame |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['input']} | {r['mean']:.1f} | {r['mean_of_max']:.1f} | {100 * r['frac_max_le_100']:.1f} % "
                     f"| {r['seconds_per_frame']:.3f} |")
    footage_overlay(OUT / "segmented_footage")                # the model over the footage
    write_summary(OUT, lines, {"iou_mean": float(np.mean(ious)), "iou_min": float(np.min(ious)), "runs": rows})


if __name__ == "__main__":
    main()
