"""Point scores of limb proposals: the fused numba kernel against the torch path it replaced.

A frame searched again by `bihs_csd` ranks 31,500 draws per limb by where the limb's axis
points fall on the foreground: 3,000 draws of the upper segment by its points, then 8 probes of
the lower segment for each and 30 x 150 lower draws, 28,500 by the lower segment's points.
The torch path (`Limb.axis_points` and `point_scores`, the oracle of
`tests/test_limb_proposals.py`) poses the whole body of every draw (`FastKinematics`), takes
the axis points and projects them with `CameraRig.project`; the kernel (`torchmocap.track.limb_kernels.ChainScorer`) re-poses the
limb's own chain from the estimate's part frames and projects and sums in the same pass.

Scene: the 3 circle cameras of the built-in synthetic scene at 384x288, random per-pixel maps
(the timing does not depend on their content), the first pose of the built-in motion, the
four limbs of `bihs_csd`, their parameters drawn within the joint limits.  Reports the median
time per limb and for a searched frame's four limbs, and the share of draws whose scores agree
(torch's batched float32 projection rounds a point at a pixel's edge now and then to the other
side; the test checks that the kernel then agrees with torch on that pose alone).

Usage: python benchmarks/limb_scores_throughput.py [--upper 3000] [--lower 28500] [--repeats 7]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from _timing import median_time

from torchmocap.body import BodyModel, PoseSpace, load_dof_set
from torchmocap.body.kinematics_fast import FastKinematics
from torchmocap.cameras.camera import CameraRig
from torchmocap.io.scene import read_scene
from torchmocap.sim.motion import Motion, builtin_motion
from torchmocap.sim.scene import SceneOptions, write_scene
from torchmocap.track.config import load_sampler
from torchmocap.track.limb_kernels import ChainScorer
from torchmocap.track.limb_proposals import limb_of, point_scores


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--upper", type=int, default=3_000, help="draws scored by the upper points per limb")
    ap.add_argument("--lower", type=int, default=28_500, help="draws scored by the lower points per limb")
    ap.add_argument("--repeats", type=int, default=7, help="timed repeats after one warm-up (median reported)")
    args = ap.parse_args()
    model = BodyModel()
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "scene"
        motion = Motion(builtin_motion(model, 1), model.lengths, 25.0, "built-in").restricted("tracking")
        write_scene(root, motion, SceneOptions(), sheet=False, progress=False)
        sc = read_scene(root)
    rig = CameraRig(sc.cameras)
    fk = FastKinematics(model, space)
    scorer = ChainScorer(fk, rig)
    g = torch.Generator().manual_seed(0)
    maps = torch.randint(0, 3, (len(sc.cameras), 288, 384), generator=g, dtype=torch.int8)
    estimate = space.clamp(space.from_full(sc.poses[0][None]))[0]
    frames = fk(estimate[None])
    base = (frames.rotations[0].numpy(), frames.translations[0].numpy())
    lo, hi = space.lower, space.upper
    parts = model.tables.part_names
    print(f"torch threads: {torch.get_num_threads()}; per limb {args.upper:,} upper and {args.lower:,} lower draws, "
          "3 cameras at 384x288")
    total_torch = total_kernel = 0.0
    for upper, lower in load_sampler("bihs_csd", space).proposals.limbs:
        limb = limb_of(model, space, upper, lower)
        cols = torch.tensor(upper + lower)
        n = max(args.upper, args.lower)
        xs = estimate[None].repeat(n, 1)
        xs[:, cols] = lo[cols] + (hi[cols] - lo[cols]) * torch.rand(n, len(cols), generator=g, dtype=torch.float64)

        def by_torch(x: torch.Tensor, low: bool) -> torch.Tensor:
            return point_scores(rig, maps, limb.axis_points(fk(x).translations, low))

        name = f"{parts[limb.path[0]]}..{parts[limb.path[-1]]}"
        for low in (False, True):
            x = xs[:args.lower if low else args.upper]
            pts = limb.points(low)
            t_torch = median_time(lambda: by_torch(x, low), args.repeats)
            t_kernel = median_time(lambda: scorer(x, base, limb.path, pts, maps), args.repeats)
            same = (by_torch(x, low) == scorer(x, base, limb.path, pts, maps)).double().mean().item()
            total_torch += t_torch
            total_kernel += t_kernel
            print(f"limb {name}, {'lower' if low else 'upper'} points: torch {1e3 * t_torch:6.1f} ms, "
                  f"kernel {1e3 * t_kernel:5.1f} ms ({t_torch / t_kernel:4.1f}x), scores equal for "
                  f"{100 * same:.3f} % of the draws")
    print(f"a searched frame's point scores (4 limbs, upper + lower): torch {total_torch:.3f} s, "
          f"kernel {total_kernel:.3f} s ({total_torch / total_kernel:.1f}x)")


if __name__ == "__main__":
    main()
