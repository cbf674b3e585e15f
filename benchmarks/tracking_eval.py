"""Tracking experiments of thesis 4.6.1 on synthetic scenes from real CMU mocap.

Scenes: a clip of a CMU session (default 13_29, 10 s from 20 s in) resampled to 25 Hz,
retargeted to our body and restricted to the `tracking` d.o.f. set, seen by ground-level circle
cameras at 384x288.  Experiments (each is one `torchmocap track` run, initialised from the
ground truth of the first frame, seed 0):

  samplers  SIR, APF, APF+CSD, PS, IHS, BIHS (as in the thesis, and our default) at about
            10^4 particle evaluations per frame,
            noise-free masks, 3 cameras (thesis Figs 4.17-4.20)
  cameras   BIHS with 1..6 cameras (thesis 4.6.1.1, Fig 4.16)
  realism   BIHS with segmentation noise (jitter 1 px, 2 holes, 1 blob, foot shadows) and a
            5 % shape mismatch (inner lengths +-5 %, outer scale +5 %)
  clips     BIHS on 8 noise-free 10 s clips of all three CMU sessions (robustness: the share of
            frames whose largest joint error is <= 100 mm, per clip and over all of them)
            (cameras, realism and clips track with --preset, default bihs; another preset
            writes <experiment>_<preset>/)
  sessions  BIHS on the whole sessions 13_29, 13_30 and 14_14 (514-970 frames; the scenes of
            benchmarks/activity_eval.py) with --seeds, started from the ground truth of
            frame 0: the issue's robustness target per sequence and seed; each run also
            evaluated after the temporal smoothing of `track --smooth W` for --smooth-windows
  heldout   the same on the CMU BVH trials 10_01, 10_03 and 11_01 (75-167 frames: soccer kicks,
            fast swings of arms and legs; their T-pose and its blend into the motion left out and
            their run-up centred in the rig, `scene --centre`, and the cameras pulled back until
            every joint stays in every image, `scene --radius fit`): motions unlike the exercise
            sessions that tuned the presets (though they were in view when bihs_robust took
            `recover.residual` and its final pass)

Writes benchmarks/results/tracking/<experiment>/{summary.md, summary.json, errors.png} and
every run's result folder.  Scenes are cached under benchmarks/results/tracking/scenes.

Result folders are reused (an interrupted experiment continues); delete them to re-measure.

Usage: python benchmarks/tracking_eval.py [--experiments samplers cameras realism clips sessions heldout]
           [--source ../shared/data/cmu/13_29.amc] [--start 20] [--duration 10]
           [--seeds 0 1 2] [--smooth-windows 3 5] [--presets bihs ...] [--preset bihs]
           [--presets-file my_presets.yaml] [--two-pass]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _results import complete, write_summary

from torchmocap import api
from torchmocap.evaluate.plots import plot_errors

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results" / "tracking"
SAMPLERS = ["sir", "apf", "apf_csd", "ps", "ihs", "bihs_thesis", "bihs"]
#: the CMU BVH trials of the ``heldout`` experiment
HELDOUT = ("10_01", "10_03", "11_01")
#: (CMU session, start s) of the 10 s clips of the `clips` experiment
CLIPS = [("13_29", 2), ("13_29", 12), ("13_29", 20), ("13_30", 0), ("13_30", 8), ("14_14", 5),
         ("14_14", 20), ("14_14", 28)]


def scene(name: str, source: Path, start: float, duration: float | None, **kw) -> Path:
    path = OUT / "scenes" / name
    if not complete(path):
        api.make_scene(path, source=source, start=start, duration=duration, fps=25.0, dof_set="tracking",
                       resume=True, **kw)
    return path


def run(scene_path: Path, out: Path, preset: str, presets_file: Path | None = None) -> dict:
    s = api.track_dataset(scene_path, out, preset=preset, resume=True, presets_file=presets_file)
    errs = np.loadtxt(out / "errors.csv", delimiter=",", skiprows=1)
    return {"preset": preset, "frames": s.frames, "seconds_per_frame": s.seconds_per_frame,
            "evaluations_per_frame": s.evaluations_per_frame, **s.errors, "_errors": errs}


def smoothed(out: Path, joints, windows: list[int]) -> dict:
    """``{"smooth<W>": joint-error summary}`` of a finished run's poses after ``track --smooth W``
    for each window, against the ground-truth ``joints (T, >= 28, 3)``."""
    from torchmocap.body.smoothing import smooth_poses
    from torchmocap.evaluate.metrics import joint_errors, summarise
    from torchmocap.io.poses import load_pose_sequence
    seq = load_pose_sequence(out / "poses.npz")
    model = seq.model()
    return {f"smooth{w}": summarise(joint_errors(model, smooth_poses(model, seq.poses.double(), w),
                                                 joints[:len(seq.poses)])).as_dict() for w in windows}


def sessions(args) -> None:
    """The ``sessions`` experiment: every preset x session x seed, raw and smoothed."""
    from activity_eval import scene as session_scene
    runs(args, "sessions", {session: session_scene(session) for session in ("13_29", "13_30", "14_14")},
         "whole CMU sessions")


def heldout(args) -> None:
    """The ``heldout`` experiment: the three CMU BVH trials of ../shared/data/cmu (kicks, with a
    run-up: their paths are centred in the rig, and the rig is as wide as it needs to be to see
    the whole body in every frame), whole, as the sessions experiment.  At the default radius
    (4 m) the body left the images of two cameras in up to 28 of 11_01's 124 frames."""
    data = args.source.parent
    scenes = {stem: scene(f"{stem}_whole_centred_fit_3cam", data / f"{stem}.bvh", 0.0, None, cameras=3, centre=True,
                          radius="fit")
              for stem in HELDOUT}
    runs(args, "heldout", scenes, "the CMU BVH trials (centred, rig fitted to keep the body in view)")


def runs(args, name: str, scenes: dict[str, Path], title: str) -> None:
    """Every preset x scene x seed from the ground truth of frame 0, raw and smoothed; writes
    ``OUT/<name>/summary.md`` (the robustness target per run)."""
    from torchmocap.io.scene import read_scene
    rows, tag = [], "_two_pass" if args.two_pass else ""
    for preset in args.presets:
        for session, sc in scenes.items():
            joints = read_scene(sc).joints
            for seed in args.seeds:
                out = OUT / name / f"{preset}{tag}_{session}_seed{seed}"
                s = api.track_dataset(sc, out, preset=preset, seed=seed, resume=True, presets_file=args.presets_file,
                                      two_pass=args.two_pass)
                rows.append({"preset": preset + tag, "session": session, "seed": seed, "frames": s.frames,
                             "seconds_per_frame": s.seconds_per_frame, "retried": s.retried,
                             "evaluations_per_frame": s.evaluations_per_frame, **s.errors,
                             **smoothed(out, joints, args.smooth_windows)})
    head = " | ".join(f"--smooth {w}: mean / <= 100 mm" for w in args.smooth_windows)
    lines = [f"# {', '.join(args.presets)}{' with track --two-pass' if args.two_pass else ''} on {title}, "
             "3 cameras, noise-free, from the ground truth of frame 0", ""]
    for preset in [p + tag for p in args.presets]:
        sel = [r for r in rows if r["preset"] == preset]
        counts = [f"{sum(r['frac_max_le_100'] >= 0.99 for r in sel)}/{len(sel)} raw"] + \
                 [f"{sum(r[f'smooth{w}']['frac_max_le_100'] >= 0.99 for r in sel)}/{len(sel)} with --smooth {w}"
                  for w in args.smooth_windows]
        frames = sum(r["frames"] for r in sel)
        within = sum(r["frac_max_le_100"] * r["frames"] for r in sel) / frames
        per_frame = sum(r["mean"] * r["frames"] for r in sel) / frames
        lines.append(f"- {preset}: runs with >= 99 % of frames within 100 mm: {', '.join(counts)}; "
                     f"{100 * within:.2f} % of all {frames} frames; mean error {per_frame:.1f} mm raw "
                     f"over all frames ({np.mean([r['mean'] for r in sel]):.1f} mm averaged over runs)")
    lines += ["", f"| preset | session | seed | frames | s/frame | evaluations/frame | frames searched again | "
              f"mean (mm) | frames max <= 100 mm | longest run > 100 mm | {head} |",
              "|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(args.smooth_windows)]
    for r in rows:
        sm = " | ".join(f"{r[f'smooth{w}']['mean']:.1f} / {100 * r[f'smooth{w}']['frac_max_le_100']:.2f} %"
                        for w in args.smooth_windows)
        lines.append(f"| {r['preset']} | {r['session']} | {r['seed']} | {r['frames']} | {r['seconds_per_frame']:.3f} | "
                     f"{r['evaluations_per_frame']:,.0f} | {r['retried']} | "
                     f"{r['mean']:.1f} | {100 * r['frac_max_le_100']:.2f} % | {r['longest_run_over_100']} | {sm} |")
    write_summary(OUT / (name + tag), lines, rows)


def report(name: str, rows: list[dict], label_key: str, title: str, fps: float) -> None:
    d = OUT / name
    d.mkdir(parents=True, exist_ok=True)
    lines = [f"# {title}", "", f"| {label_key} | evals/frame | s/frame | mean (mm) | worst frame mean | "
             "mean of per-frame max | largest | frames max <= 100 mm | longest run > 100 mm | last frame max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r[label_key]} | {r['evaluations_per_frame']:,.0f} | {r['seconds_per_frame']:.3f} | "
                     f"{r['mean']:.1f} | {r['max_of_means']:.1f} | {r['mean_of_max']:.1f} | {r['max']:.1f} | "
                     f"{100 * r['frac_max_le_100']:.1f} % | {r['longest_run_over_100']} | "
                     f"{r['last_frame_max']:.0f} |")
    write_summary(d, lines, [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows])
    runs = {str(r[label_key]): (r["_errors"][:, 1], r["_errors"][:, 2]) for r in rows}
    plot_errors(d / "errors.png", runs, fps, title=title, log=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--experiments", nargs="+", default=["samplers", "cameras", "realism"],
                    choices=["samplers", "cameras", "realism", "clips", "sessions", "heldout"])
    ap.add_argument("--source", type=Path, default=ROOT.parent / "shared" / "data" / "cmu" / "13_29.amc")
    ap.add_argument("--start", type=float, default=20.0, help="clip start (s)")
    ap.add_argument("--duration", type=float, default=10.0, help="clip length (s)")
    ap.add_argument("--presets", nargs="+", help=f"samplers to compare (default: {' '.join(SAMPLERS)}; "
                    "bihs for sessions and heldout)")
    ap.add_argument("--preset", default="bihs",
                    help="sampler of the cameras, realism and clips experiments (default: %(default)s; "
                    "another preset writes <experiment>_<preset>/)")
    ap.add_argument("--presets-file", type=Path,
                    help="a presets YAML of your own in the layout of configs/tracking/samplers.yaml (as "
                    "`track --presets-file`); result folders are named by preset, so give your presets "
                    "names of their own")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="seeds of the sessions and heldout experiments")
    ap.add_argument("--two-pass", action="store_true",
                    help="the sessions and heldout experiments track with `track --two-pass` (forwards, "
                    "backwards, merged), into <preset>_two_pass_<sequence>_seed<S>/, summarised in "
                    "<experiment>_two_pass/")
    ap.add_argument("--smooth-windows", nargs="+", type=int, default=[3, 5],
                    help="smoothing windows the sessions and heldout experiments also evaluate (track --smooth W)")
    args = ap.parse_args()
    if not args.source.exists():
        sys.exit(f"{args.source} not found: this experiment needs the CMU data of ../shared/data/cmu")
    tag = f"{args.source.stem}_{args.start:g}s_{args.duration:g}s"
    fps = 25.0
    one = args.preset                                  # the cameras, realism and clips experiments'
    label = "BIHS" if one == "bihs" else one

    def folder(experiment: str) -> str:
        return experiment if one == "bihs" else f"{experiment}_{one}"

    if "samplers" in args.experiments:
        sc = scene(f"{tag}_3cam", args.source, args.start, args.duration, cameras=3)
        rows = [run(sc, OUT / "samplers" / p, p, args.presets_file) for p in args.presets or SAMPLERS]
        report("samplers", rows, "preset", f"Samplers, {tag}, 3 cameras, noise-free", fps)
    if "cameras" in args.experiments:
        rows = []
        for n in range(1, 7):
            sc = scene(f"{tag}_{n}cam", args.source, args.start, args.duration, cameras=n)
            rows.append({**run(sc, OUT / folder("cameras") / f"{n}cam", one, args.presets_file), "cameras": n})
        report(folder("cameras"), rows, "cameras", f"{label} with 1-6 cameras, {tag}, noise-free", fps)
    if "realism" in args.experiments:
        sc = scene(f"{tag}_3cam_noisy", args.source, args.start, args.duration, cameras=3, jitter=1.0,
                   holes=2.0, blobs=1.0, shadows=True, length_error=5.0, scale_error=5.0)
        rows = [{**run(sc, OUT / folder("realism") / one, one, args.presets_file), "scene": "noise + 5 % shape mismatch"}]
        report(folder("realism"), rows, "scene", f"{label}, {tag}, segmentation noise and 5 % shape mismatch", fps)
    if "clips" in args.experiments:
        rows = []
        for stem, start in CLIPS:
            name = f"{stem}_{start:g}s_10s"
            sc = scene(f"{name}_3cam", args.source.with_name(f"{stem}.amc"), start, 10.0, cameras=3)
            rows.append({**run(sc, OUT / folder("clips") / name, one, args.presets_file), "clip": name})
        n = sum(r["frames"] for r in rows)
        ok = sum(r["frac_max_le_100"] * r["frames"] for r in rows)
        report(folder("clips"), rows, "clip", f"{label} on {len(rows)} CMU clips, 3 cameras, noise-free: "
               f"{100 * ok / n:.1f} % of all {n} frames with max <= 100 mm", fps)
    if "sessions" in args.experiments or "heldout" in args.experiments:
        args.presets = args.presets or ["bihs"]
    if "sessions" in args.experiments:
        sessions(args)
    if "heldout" in args.experiments:
        heldout(args)


if __name__ == "__main__":
    main()
