"""Where the tracking error of the CMU kicks comes from: tracks with some parameters held at the truth.

The `heldout` scenes of tracking_eval.py (CMU trials 10_01, 10_03, 11_01: kicks, 3 cameras,
384x288, noise-free masks, from the ground truth of frame 0) are tracked as `torchmocap track`
tracks them, except that before every frame the parameters of the chosen body parts are set to
the frame's ground truth in every particle and in the last estimate, and their motion-model
sigma is 0, so that no stage moves them (the diagnostic's oracle; a tracker has no such
knowledge).  The rest of the body is searched as usual.  Groups compared (--groups):

  none    nothing held: the control (the same runs as tracking_eval.py --experiments heldout)
  torso   pelvis (BEC: translation and rotation) and the coupled lumbar and thoracic spine (LS, US)
  pelvis  BEC only
  spine   LS and US only
  arms    shoulder blades, upper arms and forearms (SB, OA, UA; the torso searched)

If holding a group at the truth removes most frames over 100 mm, the search of that group is
what loses them; frames still lost with the torso held belong to the limbs.

Writes benchmarks/results/oracle/<group>/<trial>_seed<s>/ (track folders, errors.csv against
the truth) and benchmarks/results/oracle/summary.md.  Result folders are reused; delete them
to re-measure.

Usage: python benchmarks/oracle_eval.py [--groups none torso pelvis spine arms] [--seeds 0 1]
           [--preset bihs_csd]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from _results import complete, write_summary
from tracking_eval import HELDOUT, scene

from torchmocap.track.particles import ParticleSet
from torchmocap.track.run import TrackOptions, TrackRun

OUT = Path(__file__).resolve().parent / "results" / "oracle"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
#: body parts whose parameters each group holds at the truth
GROUPS = {"none": (), "torso": ("BEC", "LS", "US"), "pelvis": ("BEC",), "spine": ("LS", "US"),
          "arms": ("SBL", "OAL", "UAL", "SBR", "OAR", "UAR")}


def held_run(scene_path: Path, out: Path, parts: tuple[str, ...], preset: str, seed: int) -> dict:
    """Track ``scene_path`` into ``out`` with the reduced parameters of ``parts`` held at the
    truth (as the module docstring says); returns the run's joint-error summary."""
    if not complete(out, "track.json"):
        run = TrackRun(scene_path, out, TrackOptions(preset=preset, seed=seed), resume=False)
        tr = run.tracker
        idx = [i for i, n in enumerate(tr.space.names) if n.split(".")[0] in parts]
        samplers = {id(s): s for s in [tr.sampler, tr.retry, *tr.samplers.values()] if s is not None}
        for s in samplers.values():
            s.sigma[idx] = 0.0                      # no stage diffuses them (before any search)
        truth = tr.space.from_full(run.data.poses.double())
        run.open()
        for t in range(run.next_frame, run.stop):
            if idx:
                x = tr.particles.x.clone()
                x[:, idx] = truth[t, idx]
                tr.particles = ParticleSet(x, tr.particles.errors, tr.particles.log_w)
                tr.last = tr.last.clone()
                tr.last[idx] = truth[t, idx]
            run.step()
        errors = run.finish().errors
    else:
        errors = json.loads((out / "summary.json").read_text())["joint_errors_mm"]
    return errors


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--groups", nargs="+", default=list(GROUPS), choices=list(GROUPS),
                    help="parameter groups held at the truth (default: all; 'none' is the control)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1], help="tracking seeds (default: 0 1)")
    ap.add_argument("--preset", default="bihs_csd", help="sampler preset (default: %(default)s)")
    args = ap.parse_args()
    if not (DATA / "10_01.bvh").exists():
        sys.exit(f"{DATA} not found: this benchmark needs ../shared/data/cmu")
    scenes = {stem: scene(f"{stem}_whole_centred_fit_3cam", DATA / f"{stem}.bvh", 0.0, None, cameras=3,
                          centre=True, radius="fit") for stem in HELDOUT}
    rows = []
    for group in args.groups:
        for stem, sc in scenes.items():
            for seed in args.seeds:
                e = held_run(sc, OUT / group / f"{stem}_seed{seed}", GROUPS[group], args.preset, seed)
                rows.append({"group": group, "trial": stem, "seed": seed, **e})
    lines = [f"# {args.preset} on the CMU kicks with parameter groups held at the ground truth (an oracle "
             "diagnostic)", "", "| held at the truth | parts | runs | frames | frames max <= 100 mm | "
             "frames over 100 mm | mean joint error (mm, frame-weighted) |", "|---|---|---|---|---|---|---|"]
    for group in args.groups:
        sel = [r for r in rows if r["group"] == group]
        frames = sum(r["frames"] for r in sel)
        within = sum(r["frac_max_le_100"] * r["frames"] for r in sel)
        mean = sum(r["mean"] * r["frames"] for r in sel) / frames
        lines.append(f"| {group} | {' '.join(GROUPS[group]) or '-'} | {len(sel)} | {frames} | "
                     f"{100 * within / frames:.2f} % | {frames - round(within)} | {mean:.1f} |")
    lines += ["", "| group | trial | seed | frames | mean (mm) | frames max <= 100 mm |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['group']} | {r['trial']} | {r['seed']} | {r['frames']} | {r['mean']:.1f} | "
              f"{100 * r['frac_max_le_100']:.2f} % |" for r in rows]
    write_summary(OUT, lines, rows)


if __name__ == "__main__":
    main()
