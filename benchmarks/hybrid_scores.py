"""Which body parts make a tracked frame's misfit: hybrid poses scored against the masks (a diagnostic).

For a tracked run on a scene with ground truth (a result folder of tracking_eval.py, or of
`torchmocap track` on a `torchmocap scene` folder) and some of its frames, the shape error e_s
of the frame's masks (eq 4.26, all cameras, the tracker's own body and renderer) is computed for

  estimate            the run's estimate of the frame
  truth               the ground truth (0 px on noise-free masks of the matching body)
  truth + est G       the truth with the parameters of group G taken from the estimate:
                      what the estimate's G costs on an otherwise true body
  est + truth G       the estimate with the truth's G: whether the true G fits the estimate's
                      body better than its own G

for the groups pelvis (BEC: translation and rotation), spine (LS, US), legs, left arm (SBL, OAL,
UAL, HAL, FIL), right arm, head (HS), and pelvis, spine and legs together.  Where
`est + truth G` fits worse than the estimate although `truth + est G` is cheap, the estimate's
other parts have moved to make up for its G (a compensated pose): a better search of G alone
cannot find the truth from there.

Usage: python benchmarks/hybrid_scores.py RUN FRAME [FRAME ...]
  e.g. python benchmarks/hybrid_scores.py benchmarks/results/tracking/heldout/bihs_csd_11_01_seed0 96 98 100
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from torchmocap.body.kinematics import BodyModel
from torchmocap.body.kinematics_fast import FastKinematics
from torchmocap.body.outer import OuterShape
from torchmocap.body.pose import PoseSpace, load_dof_set
from torchmocap.errors import InputError
from torchmocap.io.scene import read_scene
from torchmocap.render.silhouette import SilhouetteRenderer

#: the parameter groups, by the body parts their d.o.f. belong to
GROUPS = {"pelvis": ("BEC",), "spine": ("LS", "US"),
          "legs": ("OSL", "USL", "FUL", "FBL", "OSR", "USR", "FUR", "FBR"),
          "left arm": ("SBL", "OAL", "UAL", "HAL", "FIL"), "right arm": ("SBR", "OAR", "UAR", "HAR", "FIR"),
          "head": ("HS",)}
GROUPS["pelvis, spine and legs"] = GROUPS["pelvis"] + GROUPS["spine"] + GROUPS["legs"]


def hybrid_rows(run: Path, frames: list[int]) -> list[dict]:
    """Per frame the e_s of the estimate, the truth and the hybrids of the module docstring, and
    the estimate's largest joint error (mm) with its part."""
    meta = json.loads((run / "track.json").read_text())
    data = read_scene(meta["dataset"])
    model = BodyModel(lengths=torch.tensor(meta["lengths"], dtype=torch.float64))
    space = PoseSpace(model.tables, load_dof_set(model.tables, meta["options"]["dof_set"]))
    if list(space.names) != list(meta["dof_names"]):
        raise InputError(f"{run}: its d.o.f. set differs from {meta['options']['dof_set']!r} as it reads now")
    fk = FastKinematics(model, space, torch.tensor(meta["template"], dtype=torch.float64))
    renderer = SilhouetteRenderer(data.cameras, OuterShape(model.tables).primitives(model.lengths, meta["scale"]))
    est = {r["frame"]: torch.tensor(r["reduced"], dtype=torch.float64)
           for r in map(json.loads, (run / "frames.jsonl").read_text().splitlines())}
    truth = space.from_full(data.poses.double())
    cols = {g: [i for i, n in enumerate(space.names) if n.split(".")[0] in parts] for g, parts in GROUPS.items()}
    names = model.tables.part_names
    rows = []
    for t in frames:
        if t not in est:
            raise InputError(f"{run}: frame {t} was not tracked (frames {min(est)}..{max(est)})")
        x, y = est[t], truth[t]
        poses, labels = [x, y], ["estimate", "truth"]
        for g, c in cols.items():
            a, b = y.clone(), x.clone()
            a[c], b[c] = x[c], y[c]
            poses += [a, b]
            labels += [f"truth + est {g}", f"est + truth {g}"]
        obs = renderer.observe(data.foreground(t), data.blocking())
        e = renderer.score_poses(torch.stack(poses), fk, obs).total.tolist()
        kin = fk(torch.stack([x, y]))
        d = (kin.translations[0] - kin.translations[1]).norm(dim=-1) * 1000.0
        j = int(d.argmax())
        rows.append({"frame": t, "max_joint_error_mm": float(d[j]), "worst_part": names[j], **dict(zip(labels, e))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path,
                    help="a track result folder (track.json, frames.jsonl) of a scene with ground truth")
    ap.add_argument("frames", type=int, nargs="+", help="frames to examine")
    args = ap.parse_args()
    if not (args.run / "track.json").exists():
        sys.exit(f"{args.run}: no track.json (not a track result folder)")
    rows = hybrid_rows(args.run, args.frames)
    keys = [k for k in rows[0] if k not in ("frame", "max_joint_error_mm", "worst_part")]
    print("| frame | largest joint error (mm) | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for r in rows:
        print(f"| {r['frame']} | {r['max_joint_error_mm']:.0f} ({r['worst_part']}) | "
              + " | ".join(f"{r[k]:.0f}" for k in keys) + " |")


if __name__ == "__main__":
    main()
