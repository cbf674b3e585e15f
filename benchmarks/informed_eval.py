"""Informed prediction with self-trained motion graphs (thesis 6.2.1, 6.2.2) on synthetic
scenes of whole CMU sessions (25 Hz, 3 circle cameras, 384x288, noise-free, the `tracking`
d.o.f. set, BIHS, seed 0, started from the ground truth of the first frame):

  (a) 13_29 tracked with an empty graph that learns online (--learn), against uninformed BIHS;
  (b) 13_30 tracked with the graph learned (torchmocap learn) from the *tracked* output of
      uninformed 13_29: matched on motion features (the default, --match-features motion)
      within 5 cm (the thesis's eps_sn, the default) and 4 cm, and on raw snippets (the
      thesis, --match-features snippet) within 5, 8 and 10 cm; with the thesis's successor
      poses (--successor-poses); with the graph also learning from 13_30 as it goes (--graph G
      --learn); against uninformed BIHS, and the control: low-variance BIHS without the
      predictions (--low-variance);
  (c) 13_30 with the neural next-pose model (checkpoints/next_pose_cmu13.pt, trained on the
      ground truth of 13_29) as a proposal beside the graph (--proposal), also making frames
      without a graph match informed (--proposal-informs), and as the only motion model (no
      graph).

Informed frames score at half resolution by default (--informed-scale 0.5); the rows marked
"full scale" score them at 384x288, and "uninformed, half scale" is uninformed BIHS scoring
every frame at half resolution (--score-scale 0.5): the speed that half resolution alone buys,
without a motion model.

Reports per run the share of frames in each mode, the mean time per frame per mode and
overall, and the joint errors.  Tracks are cached under benchmarks/results/informed, scenes
under benchmarks/results/activity/scenes (shared with benchmarks/activity_eval.py); delete a
run folder to re-measure it.  Timings need an otherwise idle machine, and this VM's speed
drifts by 10-20 % within minutes: compare speed-ups of runs made together.

Usage: python benchmarks/informed_eval.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from torchmocap import api

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
OUT = Path(__file__).resolve().parent / "results" / "informed"

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import complete, write_summary  # noqa: E402
from activity_eval import scene  # noqa: E402  (the scenes are shared with the activity experiment)


def run(name: str, session: str, **options) -> dict:
    out = OUT / name
    summary = out / "summary.json"
    if not (summary.exists() and complete(out, "track.json")):
        import shutil
        shutil.rmtree(out, ignore_errors=True)
        api.track_dataset(scene(session), out, preset="bihs", **options)
    s = json.loads(summary.read_text())
    e = s["joint_errors_mm"]
    row = {"run": name, "session": session, "frames": s["frames"], "seconds_per_frame": s["seconds_per_frame_mean"],
           "evaluations_per_frame": s["evaluations_per_frame"], "modes": s["modes"], "mean_mm": e["mean"],
           "frac_max_le_100": e["frac_max_le_100"], "longest_run_over_100": e["longest_run_over_100"]}
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    if not (DATA / "cmu" / "13_29.amc").exists():
        sys.exit(f"{DATA}/cmu is needed for this experiment")
    OUT.mkdir(parents=True, exist_ok=True)
    rows = [run("13_29_uninformed", "13_29"), run("13_29_learn_online", "13_29", learn=True)]
    graph = OUT / "graph_13_29_tracked.npz"
    if not graph.exists():
        api.learn_graph([OUT / "13_29_uninformed" / "poses.npz"], graph)
    rows += [run("13_30_uninformed", "13_30"), run("13_30_uninformed_half_scale", "13_30", score_scale=0.5)]
    rows += [run("13_30_informed", "13_30", graph=str(graph)),
             run("13_30_informed_4cm", "13_30", graph=str(graph), match_radius=0.04)]
    rows += [run(f"13_30_informed_snippets_{int(100 * r)}cm", "13_30", graph=str(graph), match_features="snippet",
                 match_radius=r) for r in (0.05, 0.08, 0.10)]
    rows += [run("13_30_informed_full_scale", "13_30", graph=str(graph), informed_scale=1.0)]
    rows += [run("13_30_informed_learning", "13_30", graph=str(graph), learn=True),
             run("13_30_informed_learning_full_scale", "13_30", graph=str(graph), learn=True, informed_scale=1.0)]
    rows += [run("13_30_informed_successor_poses", "13_30", graph=str(graph), joint_motion=False)]
    ckpt = str(ROOT / "checkpoints" / "next_pose_cmu13.pt")
    rows += [run("13_30_informed_neural_proposals", "13_30", graph=str(graph), proposal=ckpt),
             run("13_30_informed_neural_proposals_inform", "13_30", graph=str(graph), proposal=ckpt,
                 proposal_informs=True),
             run("13_30_neural_proposals_only", "13_30", proposal=ckpt, proposal_informs=True)]
    rows += [run("13_30_low_variance", "13_30", low_variance=True),
             run("13_30_low_variance_full_scale", "13_30", low_variance=True, informed_scale=1.0)]
    base = {r["session"]: r for r in rows if r["run"].endswith("uninformed")}
    half = next(r for r in rows if r["run"] == "13_30_uninformed_half_scale")
    lines = ["# Informed prediction with self-trained motion graphs (thesis 6.2.1-6.2.2)", "",
             "BIHS, 3 cameras, 384x288, 25 Hz, noise-free synthetic scenes of whole CMU sessions; the "
             "13_30 graph is learned from the tracked (not ground-truth) 13_29 poses", "",
             "| run | frames | modes (share, mean s/frame) | mean s/frame | speed-up | speed-up vs uninformed "
             "half scale | evals/frame | mean joint error (mm) | vs uninformed | frames max <= 100 mm | "
             "longest run > 100 mm |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b = base[r["session"]]
        modes = "; ".join(f"{m} {100 * v['share']:.1f} % at {v['seconds_per_frame_mean']:.3f}" for m, v in r["modes"].items())
        lines.append(f"| {r['run']} | {r['frames']} | {modes} | {r['seconds_per_frame']:.3f} | "
                     f"{b['seconds_per_frame'] / r['seconds_per_frame']:.2f}x | "
                     + (f"{half['seconds_per_frame'] / r['seconds_per_frame']:.2f}x" if r["session"] == "13_30" else "")
                     + f" | {r['evaluations_per_frame']:,.0f} | "
                     f"{r['mean_mm']:.1f} | {r['mean_mm'] - b['mean_mm']:+.1f} | {100 * r['frac_max_le_100']:.1f} % | "
                     f"{r['longest_run_over_100']} |")
    write_summary(OUT, lines, rows)


if __name__ == "__main__":
    main()
