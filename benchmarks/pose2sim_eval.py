"""Pose2Sim's real 4-camera demo (issue 5): segment, initialise from Pose2Sim's keypoints, track,
and compare our joints with Pose2Sim's keypoints.  Neither system is ground truth.

Steps (all cached in benchmarks/results/pose2sim/):

1. ``segment`` the four videos at 1/4 size (270/272 x 480 portrait) with ``--cropped-frames``
   (cam01/cam02 decode 8 px narrower than their calibration).  The footage has no empty-scene
   plate, so the codebook learns from the footage's own 100 frames (Kim et al.'s temporal filter
   drops colours seen for less than half of them): once with the default settings, once with a
   tighter codebook (``--eps 8 --brightness 0.8 1.15 --no-shadows``: skin in front of the beige
   walls otherwise matches the background; chosen on this footage by the masks' overlap with
   the body fitted to Pose2Sim's keypoints, so not an independent setting).
2. ``retarget`` Pose2Sim's TRC keypoints onto our body (lengths + per-frame poses).
3. Synchronisation, measured: the retargeted body's silhouettes overlap the masks best when
   TRC row j is paired with video frame j - SHIFT; the table lists the overlap for each shift.
4. Track each segmentation with BIHS from the retargeted pose of the video frame that TRC row 0
   belongs to, with the retargeted lengths, to the last frame.
5. Segment again with the tight codebook and ``--exclude-track`` of the tight pass's track
   (the tracked body cut out of the learning frames, which removes the subject's "ghost"), and
   track that; once more with the layered environment model (``--environment``: the body's
   colours learned from the initial pose, foreground that does not look human blocked; on
   every 10th frame it blocks 28 % of the foreground outside the retargeted body, 2 % inside);
   and with foreground completion on top (``--complete-foreground 8``: near each body part of
   the last estimate, pixels of that part's learned colours join the foreground where those
   colours are rare around the part; it finds the standing shank again, which the codebook
   learned as background).
6. Segment once more with ``--exclude-track`` of that completion track (seed 0), now with a
   ``--exclude-margin`` of REFINED_MARGIN px instead of 10: the first exclusion's track lost the
   standing leg, so the leg was learned as background again, and its 10 px margin left a fringe
   of never-learned (foreground) pixels around every part that hardly moves; the completion
   track covers the leg, and its smaller margin keeps the fringe thin.  Track that as in step 5,
   with ``bihs`` (the runs above) and with the default preset of ``torchmocap track``.
7. Control: the same tracker on masks rendered from the retargeted poses themselves
   (synthetic, noise-free).  It shows what the tracker does with these cameras and this body
   when the masks are right; it is NOT a result on real footage.

Compared joints: hips, knees, ankles, shoulders, elbows and wrists (our OSL/OSR, USL/USR,
FUL/FUR, OAL/OAR, UAL/UAR, HAL/HAR of configs/retarget/pose2sim.yaml), per joint and frame the
3-D distance in mm, of the tracked poses and of the same after the temporal smoothing of
``track --smooth 5`` (thesis 3.4).

Writes benchmarks/results/pose2sim/{summary.md, summary.json, distances.png} and
track_refined/overlay_footage.mp4 (our model over the footage, for the best real-footage run).

Usage: python benchmarks/pose2sim_eval.py [--seeds 3]
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import torch
from _results import complete, write_summary

from torchmocap import api
from torchmocap.body import BodyModel
from torchmocap.body.outer import OuterShape, world_ellipsoids
from torchmocap.body.smoothing import smooth_poses
from torchmocap.config import DEFAULT_PRESET
from torchmocap.evaluate.metrics import summarise
from torchmocap.evaluate.plots import plot_errors
from torchmocap.io.masks import open_dataset
from torchmocap.io.poses import PoseSequence, load_pose_sequence, save_pose_sequence
from torchmocap.motion.snippets import JointTrack
from torchmocap.render.silhouette import SilhouetteRenderer
from torchmocap.retarget.fit import load_correspondence
from torchmocap.retarget.sources import load_source
from torchmocap.segment.overlay import footage_overlay

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "pose2sim_demo"
OUT = HERE / "results" / "pose2sim"
TRC = DATA / "pose2sim_output" / "S00_P00_T01_BalancingTrial_0-100.trc"
SCALE, FPS = 0.25, 60.0
COMPLETION = 8            # px of --complete-foreground at SCALE
REFINED_MARGIN = 1        # px of --exclude-margin of the last segmentation (step 6)
SMOOTH = 5                # frames of the temporal smoothing reported beside the raw tracks (thesis 3.4's window)
TIGHT = {"eps": 8.0, "brightness": (0.8, 1.15), "shadows": False}
JOINTS = ("LHip", "LKnee", "LAnkle", "RHip", "RKnee", "RAnkle",
          "LShoulder", "LElbow", "LWrist", "RShoulder", "RElbow", "RWrist")


def joints(poses_file: Path, names: dict, smooth: int = 0) -> np.ndarray:
    """``(T, 12, 3)`` positions (m) of the compared joints of a native pose file, after the
    temporal smoothing of ``track --smooth`` over ``smooth`` frames (0: as tracked)."""
    seq = load_pose_sequence(poses_file)
    model = seq.model()
    poses = smooth_poses(model, seq.poses.double(), smooth) if smooth else seq.poses
    track = JointTrack.from_poses(model, poses, seq.fps, str(poses_file))
    return track.positions[:, [model.tables.part_index(names[j]) for j in JOINTS]]


def posed_body(poses_file: Path):
    """A pose file's body: its kinematics over the ``T`` frames and its outer-shape ellipsoids."""
    seq = load_pose_sequence(poses_file)
    model = BodyModel(lengths=seq.lengths.double())
    with torch.no_grad():
        return model(seq.poses.double()), OuterShape(model.tables).primitives(model.lengths, 1.0)


def silhouettes(poses_file: Path, cameras) -> np.ndarray:
    """``(T, C, H_max, W_max)`` bool silhouettes of a pose file's body on ``cameras``."""
    kin, ell = posed_body(poses_file)
    return SilhouetteRenderer(cameras, ell).render(kin).numpy()


def best_shift(sil: np.ndarray, data, shifts=range(-3, 4)) -> tuple[int, dict]:
    """The shift s maximising the IoU of the silhouette of TRC row j with the masks of video
    frame j - s, summed over the frames all shifts share; returns (s, {s: IoU})."""
    n = len(data)
    masks = [data.foreground(t) for t in range(n)]
    rows = range(max(0, max(shifts)), min(len(sil), n + min(shifts)))     # row j and frame j - s exist for every s
    iou = {}
    for s in shifts:
        inter = union = 0
        for j in rows:
            for c, cam in enumerate(data.cameras):
                w, h = cam.size
                a, b = sil[j, c, :h, :w], masks[j - s][c]
                inter += int((a & b).sum())
                union += int((a | b).sum())
        iou[s] = inter / union
    return max(iou, key=iou.get), iou


def write_rendered_masks(sil: np.ndarray, data, first: int, folder: Path) -> Path:
    """The control's mask folder: row j's silhouette as video frame j + first."""
    if (folder / "done").exists():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.toml").write_bytes((data.root / "cameras.toml").read_bytes())
    for j in range(len(sil)):
        t = j + first
        if not 0 <= t < len(data):
            continue
        for c, cam in enumerate(data.cameras):
            w, h = cam.size
            (folder / "masks" / cam.name).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / "masks" / cam.name / f"{t:06d}.png"), sil[j, c, :h, :w].astype(np.uint8) * 255)
    for t in range(len(data)):              # frames without a TRC row: empty masks
        for cam in data.cameras:
            p = folder / "masks" / cam.name / f"{t:06d}.png"
            if not p.exists():
                cv2.imwrite(str(p), np.zeros((cam.size[1], cam.size[0]), np.uint8))
    (folder / "done").write_text("ok\n")
    return folder


def segmented(name: str, **kw) -> Path:
    """``OUT/name``: the demo's videos segmented at SCALE from their own 100 frames (cached)."""
    videos = [DATA / "videos" / f"cam0{i}.mp4" for i in range(1, 5)]
    api.segment_footage(videos, DATA / "calibration" / "Calib_scene.toml", OUT / name, learn_frames=100,
                        scale=SCALE, cropped=True, **kw)
    return OUT / name


def tracked(dataset: Path, run: Path, first: int, init: Path, n: int, preset: str = "bihs", **options) -> Path:
    if not complete(run, "track.json"):
        api.track_dataset(dataset, run, frames=f"{first}:{n}", init=str(init), body=str(init), fps=FPS,
                          preset=preset, resume=run.exists(), **options)
    return run


def offsets(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """``(m, 12, 3)`` mm from Pose2Sim's keypoints to a run's ``joints`` (video frames first..)."""
    m = min(len(ours), len(theirs))
    return (ours[:m] - theirs[:m]) * 1000.0


def distances(run: Path, theirs: np.ndarray, names: dict, smooth: int = 0) -> np.ndarray:
    """``(m, 12)`` mm between a run's joints (smoothed over ``smooth`` frames, see
    :func:`joints`) and Pose2Sim's keypoints."""
    return np.linalg.norm(offsets(joints(run / "poses.npz", names, smooth), theirs), axis=-1)


def shoulder_width(positions: np.ndarray) -> float:
    """Mean distance (mm) between the shoulders of ``(T, 12, 3)`` compared joints (m)."""
    i, k = JOINTS.index("LShoulder"), JOINTS.index("RShoulder")
    return float(np.linalg.norm(positions[:, i] - positions[:, k], axis=-1).mean() * 1000.0)


def hip_turn(ours: np.ndarray, theirs: np.ndarray) -> float:
    """Mean angle (deg, about the vertical; positive counter-clockwise seen from above) from the
    line between Pose2Sim's hip keypoints to the line between our hip joints, ``(T, 12, 3)``
    compared joints each (frames paired as in :func:`offsets`)."""
    m = min(len(ours), len(theirs))
    i, k = JOINTS.index("LHip"), JOINTS.index("RHip")
    a, b = ours[:m, i] - ours[:m, k], theirs[:m, i] - theirs[:m, k]
    turn = np.arctan2(a[:, 1], a[:, 0]) - np.arctan2(b[:, 1], b[:, 0])
    return float(np.degrees(np.angle(np.exp(1j * turn))).mean())


def lowest_point(poses_file: Path) -> np.ndarray:
    """``(T,)`` height (m, world z) of the lowest point of a pose file's body surface."""
    centres, axes = world_ellipsoids(*posed_body(poses_file))
    return (centres[..., 2] - axes[..., 2, :].norm(dim=-1)).min(1).values.numpy()


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3,
                    help="tracking seeds of the runs with the environment model (default 3; the others: seed 0)")
    args = ap.parse_args()
    if not TRC.exists():
        sys.exit(f"{TRC} not found: this benchmark needs ../shared/data/pose2sim_demo")
    masks = segmented("masks")
    data = open_dataset(masks, FPS)
    fit = OUT / "retarget.npz"
    if not fit.exists():
        api.retarget_file(TRC, fit, report=OUT / "retarget.txt")
    src = load_source(TRC)
    corr = load_correspondence("pose2sim")
    names = dict(zip(corr.source_joints, corr.model_joints))
    theirs = np.stack([src.positions[:, src.names.index(j)] for j in JOINTS], 1)       # (rows, 12, 3)
    sil = silhouettes(fit, data.cameras)
    shift, ious = best_shift(sil, data)
    first = -shift                            # the video frame of TRC row 0
    if first < 0:
        sys.exit(f"TRC row 0 is video frame {first}: cannot initialise there")
    seq = load_pose_sequence(fit)
    init = OUT / "init.npz"
    save_pose_sequence(init, PoseSequence(seq.poses[:1], seq.lengths, FPS))
    n = len(data)
    tight = tracked(segmented("masks_tight", **TIGHT), OUT / "track_tight", first, init, n)
    excluded = segmented("masks_excluded", exclude_track=str(tight), **TIGHT)
    completion = {"environment": True, "complete_foreground": COMPLETION}
    completed = tracked(excluded, OUT / "track_completion", first, init, n, **completion)
    refined = segmented("masks_refined", exclude_track=str(completed), exclude_margin=REFINED_MARGIN, **TIGHT)
    control = write_rendered_masks(sil, data, first, OUT / "control_masks")
    rows, curves = [], {}
    for label, dataset, run, options in (
            ("real footage: default codebook", masks, OUT / "track", {}),
            ("real footage: tight codebook", OUT / "masks_tight", tight, {}),
            ("real footage: tight codebook, tight track's body excluded", excluded, OUT / "track_excluded", {}),
            ("real footage: the same, environment model", excluded, OUT / "track_environment", {"environment": True}),
            ("real footage: the same, environment model, foreground completion", excluded, completed, completion),
            (f"real footage: segmented again around the completion track ({REFINED_MARGIN} px margin), "
             "the same tracking", refined, OUT / "track_refined", completion),
            (f"real footage: the same masks and tracking with the default preset {DEFAULT_PRESET}", refined,
             OUT / "track_refined_default", {**completion, "preset": DEFAULT_PRESET}),
            ("control: masks rendered from the retargeted keypoints", control, OUT / "control_track", {})):
        tracked(dataset, run, first, init, n, **options)
        iou = best_shift(sil, open_dataset(dataset, FPS), [shift])[1][shift]
        ours = joints(run / "poses.npz", names)
        off = offsets(ours, theirs)
        d = np.linalg.norm(off, axis=-1)
        e = summarise(d)
        curves[label.split(": ")[-1]] = (d.mean(1), d.max(1))
        per_seed = [e.mean]
        smoothed = [float(distances(run, theirs, names, SMOOTH).mean())]
        if options.get("environment"):                 # the best runs again with other seeds
            for seed in range(1, args.seeds):
                again = tracked(dataset, run.with_name(f"{run.name}_seed{seed}"), first, init, n, seed=seed, **options)
                per_seed.append(float(distances(again, theirs, names).mean()))
                smoothed.append(float(distances(again, theirs, names, SMOOTH).mean()))
        rows.append({"run": label, "frames": len(d), "mask_iou": iou, "per_seed_mean": per_seed,
                     "per_seed_mean_smoothed": smoothed,
                     "mean_offset_mm": off.reshape(-1, 3).mean(0).round(1).tolist(),
                     "lowest_point_mm": float(np.median(lowest_point(run / "poses.npz")) * 1000.0),
                     "shoulder_width_mm": shoulder_width(ours), "hip_turn_deg": hip_turn(ours, theirs),
                     "per_joint_mm": dict(zip(JOINTS, d.mean(0).round(1).tolist())), **e.as_dict()})
    fitted = joints(fit, names)
    retargeted = np.linalg.norm(fitted - theirs, axis=-1) * 1000.0
    plot_errors(OUT / "distances.png", curves, FPS, first,
                title="our joints vs Pose2Sim's keypoints (neither is ground truth)")
    footage_overlay(OUT / "track_refined")
    lines = ["# Pose2Sim demo: our tracking vs Pose2Sim's keypoints (a peer system, not ground truth)", "",
             f"4 real cameras, 1/4 size ({', '.join(f'{c.size[0]}x{c.size[1]}' for c in data.cameras)}), "
             f"60 Hz, BIHS; compared joints: {', '.join(JOINTS)}", "",
             "Synchronisation: IoU of the retargeted body with the masks when TRC row j is video frame j - shift: "
             + ", ".join(f"{s:+d}: {v:.3f}" for s, v in sorted(ious.items()))
             + f"; used shift {shift:+d} (TRC row 0 = video frame {first})", "",
             f"Retargeting residual on the compared joints: {retargeted.mean():.1f} mm "
             "(how closely our body can follow Pose2Sim's keypoints at all)", "",
             "Mask IoU: the masks' overlap with the retargeted body's silhouettes (a fitted body, not the truth).", "",
             "Mean distance: of seed 0 (the run the other columns describe); the runs with the environment model "
             f"also with seeds 1-{args.seeds - 1}, and their mean over seeds; smoothed: the same runs after the "
             f"temporal smoothing of `track --smooth {SMOOTH}` (thesis 3.4, {SMOOTH} frames at 60 Hz).", "",
             "Mean offset: of our joints from Pose2Sim's keypoints, world x/y/z (z up; z = 0 is the "
             "calibration's ground plane, the floor); lowest point: median over frames of the height of our "
             "body's lowest surface point (the body retargeted onto Pose2Sim's keypoints: "
             f"{np.median(lowest_point(fit)) * 1000:.0f} mm).", "",
             "Shoulder width: mean distance between our shoulder joints (Pose2Sim's keypoints: "
             f"{shoulder_width(theirs):.0f} mm; the retargeted body: {shoulder_width(fitted):.0f} mm).", "",
             "Hip turn: mean angle about the vertical from the line between Pose2Sim's hip keypoints to the line "
             f"between our hip joints (the retargeted body: {hip_turn(fitted, theirs):+.1f} deg).", "",
             "| run | frames | mask IoU | mean distance (mm) | per seed (mm) | mean over seeds (mm) | "
             "smoothed, per seed (mm) | smoothed, mean over seeds (mm) | "
             "mean of per-frame max | frames max <= 100 mm | mean offset x/y/z (mm) | lowest point (mm) | "
             "shoulder width (mm) | hip turn (deg) | " + " | ".join(JOINTS) + " |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(JOINTS)]
    for r in rows:
        seeds = " / ".join(f"{v:.1f}" for v in r["per_seed_mean"])
        smoothed = " / ".join(f"{v:.1f}" for v in r["per_seed_mean_smoothed"])
        lines.append(f"| {r['run']} | {r['frames']} | {r['mask_iou']:.3f} | {r['mean']:.1f} | {seeds} | "
                     f"{np.mean(r['per_seed_mean']):.1f} | {smoothed} | {np.mean(r['per_seed_mean_smoothed']):.1f} | "
                     f"{r['mean_of_max']:.1f} | "
                     f"{100 * r['frac_max_le_100']:.1f} % | {' / '.join(f'{v:.0f}' for v in r['mean_offset_mm'])} | "
                     f"{r['lowest_point_mm']:.0f} | {r['shoulder_width_mm']:.0f} | {r['hip_turn_deg']:+.1f} | "
                     + " | ".join(f"{r['per_joint_mm'][j]:.0f}" for j in JOINTS) + " |")
    write_summary(OUT, lines, {"shift": shift, "iou_by_shift": ious, "retarget_residual_mm": float(retargeted.mean()),
                               "runs": rows})


if __name__ == "__main__":
    main()
