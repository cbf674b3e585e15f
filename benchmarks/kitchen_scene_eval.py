"""The layered environment model with appearance filtering (thesis 5.2, Figs 5.5, 5.6, 5.9) on
a synthetic kitchen scene rendered in colour.

Scene: CMU 13_29, 10 s from 20 s, 25 Hz, the `tracking` d.o.f. set, 4 ceiling-corner cameras
(384x288) of a 6 x 4.5 x 2.8 m room, noise-free background subtraction against a plate of the
room as it stands at frame 0.  Kitchen variant: a counter (1.6 x 0.4 x 0.9 m, centre
(0, 0.6, 0.45)) that hides the lower legs in two of the four cameras (static blocking layer
I_B), and a cupboard door beside the subject (``torchmocap.sim.objects.default_door``) that
swings open between 1 and 2.5 s and stays open: where it swings to and where it swung from
are foreground for the remaining 7.5 s.  The subject wears skin / a blue shirt / dark
trousers / shoes, the counter is wood-coloured (close to shaded skin: a deliberate confusion).
The blocking layer I_B marks the counter and the door's closed position, as a user marks the
furniture that may hide the person (thesis 5.2.2; ``SceneOptions.mark_doors``): in camera 1 the
open door stands where the plate has the closed one, so a forearm behind it leaves no trace in
I_F.

Runs BIHS (initialised from the ground truth of the first frame) per seed on

  unoccluded                     the scene without counter and door
  kitchen, no environment model  the kitchen masks as they are (--no-blocking)
  kitchen, blocking layers       with the counter's I_B (eqs 5.5-5.6)
  kitchen, environment model     I_B plus the appearance filter (--environment, eqs 5.7-5.9;
                                 appearance learned at frame 0) and the colour weight of the
                                 head (eqs 5.1-5.4, the default --colour-term head)
  kitchen, environment, no colour term        the same with --colour-term off
  kitchen, environment, refined every 25 frames   --appearance-refresh 25
  kitchen, environment model, door not marked      the environment model on a kitchen whose I_B
                                 marks the counter only (``mark_doors=False``)
  two people, person P, blocking layers / environment model   the kitchen with a second person
                                 (CMU 14_14 from 20 s, another subject, moved by (-0.9, -0.5) m,
                                 in a red shirt and khaki trousers) who passes close by; each
                                 person tracked on their own (--person P), the other filtered by
                                 the appearance model as a dynamic object; then a second round in
                                 which each excludes the other's first-round track (--exclude)
  two people, person P, joint tracking, environment model   both people tracked together
                                 (--people 0 1): frame by frame, each without the other's
                                 silhouette at the other's latest estimate, except where its own
                                 last estimate is in front (one pass, no rounds)
  kitchen, perfect dynamic-object filter    the control: eqs 5.7-5.9 with the scene's true
                                 dynamic-object pixels in place of I_H (what a flawless appearance
                                 model would give; the rest of the error is the information the
                                 blocked regions take away)

and reports the joint errors (mean over seeds and per seed), the share of door pixels the
appearance mask I_H calls human, and the time per frame.  Issue target: the environment model
brings the mean joint error within 10 mm of the unoccluded scene.  Writes
benchmarks/results/kitchen_scene/{summary.md, summary.json, errors.png, masks.png}; scenes and
runs are cached (delete them to re-measure).

Usage: python benchmarks/kitchen_scene_eval.py [--seeds 3] [--duration 10]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from _results import complete, write_summary

from torchmocap import api
from torchmocap.evaluate.plots import plot_errors
from torchmocap.io.scene import read_scene
from torchmocap.sim.motion import Motion, mocap_motion
from torchmocap.sim.objects import default_door, kitchen_counter
from torchmocap.sim.scene import SceneOptions, write_scene

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT.parent / "shared" / "data" / "cmu" / "13_29.amc"
SECOND = ROOT.parent / "shared" / "data" / "cmu" / "14_14.amc"
OUT = Path(__file__).resolve().parent / "results" / "kitchen_scene"
def _run_dir(label: str, seed: int, duration: float) -> Path:
    return OUT / "runs" / f"{duration:g}s" / f"{label.replace(', ', '_').replace(' ', '_')}_seed{seed}"


TWO = [(f"two people, person {p}, {what}", "two", {"person": p, **opts})
       for p in (0, 1) for what, opts in (("blocking layers", {}), ("environment model", {"environment": True}))]
#: a second round: each person excluding the other's first-round track (same seed)
TWO += [(f"two people, person {p}, environment model, other person excluded", "two",
         lambda seed, duration, p=p: {"person": p, "environment": True,
                                      "exclude": (str(_run_dir(f"two people, person {1 - p}, environment model",
                                                               seed, duration)),)})
        for p in (0, 1)]
RUNS = [("unoccluded", "clean", {}),
        ("kitchen, no environment model", "kitchen", {"ignore_blocking": True}),
        ("kitchen, blocking layers", "kitchen", {}),
        ("kitchen, environment model", "kitchen", {"environment": True}),
        ("kitchen, environment, no colour term", "kitchen", {"environment": True, "colour_term": "off"}),
        ("kitchen, environment, refined every 25 frames", "kitchen", {"environment": True, "appearance_refresh": 25}),
        ("kitchen, environment model, door not marked", "unmarked", {"environment": True})]


def _row(label: str, per_seed: list[dict]) -> dict:
    row = {"run": label, "mean": float(np.mean([p["mean"] for p in per_seed])), "per_seed": per_seed,
           "frac_max_le_100": float(np.mean([p["frac_max_le_100"] for p in per_seed])),
           "seconds_per_frame": float(np.mean([p["seconds_per_frame"] for p in per_seed]))}
    print(json.dumps({k: v for k, v in row.items() if k != "per_seed"}), flush=True)
    return row


def _seed_result(out: Path, seed: int, scene_path: Path, environment: bool, label: str, curves: dict) -> dict:
    """One seed's figures of a finished run (seed 0's error curves go into ``curves``)."""
    s = json.loads((out / "summary.json").read_text())
    if seed == 0:
        e = np.loadtxt(out / "errors.csv", delimiter=",", skiprows=1)
        curves[label] = (e[:, 1], e[:, 2])
    return {"seed": seed, "seconds_per_frame": s["seconds_per_frame_median"],
            "door_pixels_human": door_leak(out, scene_path) if environment else None, **s["joint_errors_mm"]}


def scene(name: str, kitchen: bool, duration: float, second: bool = False, mark_doors: bool = True) -> Path:
    path = OUT / "scenes" / f"{name}_{duration:g}s"
    if not complete(path):
        motion = mocap_motion(SOURCE, 25.0, start=20.0, duration=duration).restricted("tracking")
        others = ()
        if second:
            b = mocap_motion(SECOND, 25.0, start=20.0, duration=duration).restricted("tracking")
            poses = b.poses.clone()
            poses[:, :2] += torch.tensor([-0.9, -0.5], dtype=poses.dtype)
            others = (Motion(poses, b.lengths, b.fps, b.source + " moved by (-0.9, -0.5) m"),)
        opts = SceneOptions(rig="ceiling", cameras=4, colour=True,
                            occluders=(kitchen_counter(),) if kitchen else (),
                            dynamic_objects=(default_door(),) if kitchen else (), mark_doors=mark_doors)
        write_scene(path, motion, opts, resume=True, others=others)
    return path


def final_appearance(run: Path, scene_path: Path):
    """The scene and the appearance model a run ended with."""
    from torchmocap.body.kinematics import BodyModel
    from torchmocap.body.outer import OuterShape
    from torchmocap.observe.appearance import AppearanceModel
    d = read_scene(scene_path)
    scale = json.loads((run / "track.json").read_text())["scale"]
    model = BodyModel(lengths=d.tracking_lengths)
    am = AppearanceModel(model, OuterShape(model.tables).primitives(model.lengths, scale))
    am.load(run / "appearance.npz")
    return d, am


def door_leak(run: Path, scene_path: Path) -> float:
    """Share of the dynamic-object pixels of every 10th frame that the run's final appearance
    model calls human."""
    d, am = final_appearance(run, scene_path)
    hit = total = 0
    for t in range(0, len(d), 10):
        for img, dyn in zip(d.images(t), d.dynamic(t)):
            hit += int((am.human_mask(img) & dyn).sum())
            total += int(dyn.sum())
    return hit / max(total, 1)


def mask_figure(path: Path, scene_path: Path, run: Path, frame: int) -> None:
    """Image, I_F and the filtered I'_F (white) / blocked I''_B (blue) of one frame in every
    camera (Fig 5.5 style), with the run's final appearance model."""
    import cv2

    from torchmocap.observe.layers import environment_layers
    d, am = final_appearance(run, scene_path)
    fg, imgs = d.foreground(frame), d.images(frame)
    f2, b2 = environment_layers(fg, [am.human_mask(i) for i in imgs], d.blocking())
    grey = [np.repeat((m * 255).astype(np.uint8)[..., None], 3, 2) for m in fg]
    layers = [np.stack([f * 255, f * 255, (~b) * 160], -1).astype(np.uint8) for f, b in zip(f2, b2)]
    sheet = np.vstack([np.hstack(imgs), np.hstack(grey), np.hstack(layers)])
    cv2.imwrite(str(path), cv2.resize(sheet, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)[..., ::-1])


def perfect_filter(scene_path: Path, out: Path, seed: int) -> dict:
    """Track with eqs 5.7-5.9 applied to the scene's true dynamic-object pixels (the control);
    cached as out/summary.json."""
    if (out / "summary.json").exists():
        return json.loads((out / "summary.json").read_text())
    import time

    import torch

    from torchmocap.body.kinematics import BodyModel
    from torchmocap.body.pose import PoseSpace, load_dof_set
    from torchmocap.evaluate.metrics import joint_errors, summarise
    from torchmocap.observe.layers import environment_layers
    from torchmocap.track.config import load_sampler
    from torchmocap.track.tracker import Tracker
    d = read_scene(scene_path)
    model = BodyModel(lengths=d.tracking_lengths)
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    tracker = Tracker(d.cameras, model, space, load_sampler("bihs", space), d.fps, d.poses[0].double(),
                      scale=d.tracking_scale, seed=seed)
    tracker.start(space.from_full(d.poses[:1].double())[0])
    poses, secs = [], []
    for t in range(len(d)):
        fg, blk = environment_layers(d.foreground(t), [~m for m in d.dynamic(t)], d.blocking())
        t0 = time.perf_counter()
        poses.append(tracker.track(t, fg, blk).pose)
        secs.append(time.perf_counter() - t0)
    s = {"seed": seed, "seconds_per_frame": float(np.median(secs)), "door_pixels_human": None,
         **summarise(joint_errors(model, torch.stack(poses), d.joints)).as_dict()}
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(s, indent=2))
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="tracking seeds per run (default 3)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of 13_29 from 20 s (default 10)")
    args = ap.parse_args()
    if not SOURCE.exists():
        sys.exit(f"{SOURCE} not found: this experiment needs the CMU data of ../shared/data/cmu")
    scenes = {"clean": scene("clean", False, args.duration), "kitchen": scene("kitchen", True, args.duration),
              "unmarked": scene("kitchen_door_unmarked", True, args.duration, mark_doors=False),
              "two": scene("two_people", True, args.duration, second=True)}
    rows, curves = [], {}
    for label, which, options in RUNS + TWO:
        per_seed = []
        for seed in range(args.seeds):
            out = _run_dir(label, seed, args.duration)
            opts = options(seed, args.duration) if callable(options) else options
            if not complete(out, "track.json"):                   # a finished run is reused as it is
                api.track_dataset(scenes[which], out, preset="bihs", seed=seed, resume=True, **opts)
            per_seed.append(_seed_result(out, seed, scenes[which], opts.get("environment"), label, curves))
        rows.append(_row(label, per_seed))
    for p in (0, 1):                       # both people tracked together, one run per seed
        label = f"two people, person {p}, joint tracking, environment model"
        per_seed = []
        for seed in range(args.seeds):
            out = _run_dir("two people, joint tracking, environment model", seed, args.duration)
            if not complete(out / f"person{p}", "track.json"):
                api.track_people(scenes["two"], out, (0, 1), preset="bihs", seed=seed, resume=True, environment=True)
            per_seed.append(_seed_result(out / f"person{p}", seed, scenes["two"], True, label, curves))
        rows.append(_row(label, per_seed))
    rows.append(_row("kitchen, perfect dynamic-object filter", [
        perfect_filter(scenes["kitchen"], OUT / "runs" / f"{args.duration:g}s" / f"perfect_filter_seed{seed}", seed)
        for seed in range(args.seeds)]))
    base = rows[0]["mean"]
    lines = ["# Layered environment model with appearance filtering (thesis 5.2) on a synthetic kitchen", "",
             f"CMU 13_29 from 20 s, {args.duration:g} s, 4 ceiling cameras, 384x288, colour images, BIHS, "
             f"seeds 0-{args.seeds - 1}; a counter hides the lower legs in two views, a cupboard door swings "
             "open beside the subject at 1-2.5 s", "",
             "| run | mean joint error (mm), mean over seeds | vs unoccluded | per seed | frames max <= 100 mm | "
             "door pixels called human | s/frame |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        seeds = " / ".join(f"{p['mean']:.1f}" for p in r["per_seed"])
        leak = [p["door_pixels_human"] for p in r["per_seed"] if p["door_pixels_human"] is not None]
        lines.append(f"| {r['run']} | {r['mean']:.1f} | {r['mean'] - base:+.1f} | {seeds} | "
                     f"{100 * r['frac_max_le_100']:.1f} % | {f'{100 * np.mean(leak):.1f} %' if leak else '-'} | "
                     f"{r['seconds_per_frame']:.3f} |")
    write_summary(OUT, lines, rows)
    plot_errors(OUT / "errors.png", curves, 25.0, title="kitchen scene: joint errors (seed 0)", log=True)
    env0 = OUT / "runs" / f"{args.duration:g}s" / "kitchen_environment_model_seed0"
    mask_figure(OUT / "masks.png", scenes["kitchen"], env0, min(int(3.0 * 25), int(args.duration * 25) - 1))


if __name__ == "__main__":
    main()
