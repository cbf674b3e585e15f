"""Motion for synthetic scenes: the built-in motion (no data needed), retargeted real mocap,
and resampling to a chosen frame rate (e.g. CMU 120 Hz -> 25 Hz)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..errors import InputError


@dataclass(frozen=True)
class Motion:
    """``poses (T, 87)`` full poses, ``lengths (43,)`` (m) of the body that performs them,
    ``fps``, a one-line description of where they came from and ``start``, the time (s) of
    the first pose in the source recording (what its frame labels count from)."""

    poses: torch.Tensor
    lengths: torch.Tensor
    fps: float
    source: str
    start: float = 0.0

    def restricted(self, dof_set: str) -> "Motion":
        """The motion projected onto a d.o.f. set (``configs/body/dof_sets.yaml``): parameters
        outside it are set to the null pose's and coupled spine joints to their least-squares
        coupled values, so that a tracker of that set can represent the ground truth exactly."""
        from ..body.pose import PoseSpace, load_dof_set
        from ..body.tables import load_tables
        tables = load_tables()
        space = PoseSpace(tables, load_dof_set(tables, dof_set))
        poses = space.to_full(space.clamp(space.from_full(self.poses.double())))
        return replace(self, poses=poses, source=f"{self.source}, restricted to the {dof_set!r} d.o.f. set")

    def centred(self, target: tuple[float, float] = (0.0, 0.0)) -> "Motion":
        """The motion moved on the floor so that the box around its pelvis path is centred on
        ``target`` (x, y in m; the synthetic rigs look at the origin)."""
        xy = self.poses[:, :2].double()
        shift = torch.tensor(target, dtype=torch.float64) - (xy.min(0).values + xy.max(0).values) / 2
        poses = self.poses.clone()
        poses[:, :2] += shift.to(poses.dtype)
        return replace(self, poses=poses, source=f"{self.source}, moved by ({float(shift[0]):+.2f}, "
                       f"{float(shift[1]):+.2f}) m to centre its path in the rig")


def builtin_motion(model: BodyModel, frames: int = 75, fps: float = 25.0) -> torch.Tensor:
    """A short built-in motion needing no data: stepping in place while raising the arms and
    turning slowly.  Returns ``(frames, 87)`` full poses standing on the floor (z = 0)."""
    t = model.tables
    tt = torch.arange(frames, dtype=torch.float64) / fps
    p = torch.zeros(frames, model.full_dim, dtype=torch.float64)

    def put(part, axis, values):
        p[:, 3 + 3 * t.part_index(part) + "tnb".index(axis)] = values

    w = 2 * math.pi * 0.8
    put("BEC", "t", 0.4 * torch.sin(2 * math.pi * tt / (frames / fps)))
    for side, phase in (("L", 0.0), ("R", math.pi)):
        lift = torch.clamp(torch.sin(w * tt + phase), min=0)
        put(f"OS{side}", "b", 0.9 * lift)
        put(f"US{side}", "n", 1.4 * lift)
        put(f"OA{side}", "b", 0.6 * (1 - torch.cos(w * tt / 2)) / 2 * 1.5)
        put(f"UA{side}", "n", -0.6 * (1 - torch.cos(w * tt + phase)) / 2)
    rest = model(torch.zeros(1, model.full_dim, dtype=torch.float64))
    p[:, 2] = -rest.joints[0, model.joint_names.index("FBL"), 2] + 0.028
    return p


def resample_times(n_in: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Sample times (in input frames, fractional) of a resampling from fps_in to fps_out."""
    if fps_in <= 0 or fps_out <= 0:
        raise InputError(f"frame rates must be positive, got {fps_in} -> {fps_out}")
    duration = (n_in - 1) / fps_in
    n_out = int(math.floor(duration * fps_out + 1e-9)) + 1
    return np.arange(n_out) * (fps_in / fps_out)


def _interpolate(x: np.ndarray, times: np.ndarray) -> np.ndarray:
    i0 = np.clip(np.floor(times).astype(int), 0, len(x) - 1)
    i1 = np.clip(i0 + 1, 0, len(x) - 1)
    a = (times - i0).reshape(-1, *([1] * (x.ndim - 1)))
    return (1 - a) * x[i0] + a * x[i1]


def resample_positions(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling of ``(T, S, 3)`` joint positions."""
    return _interpolate(np.asarray(positions, dtype=float), resample_times(len(positions), fps_in, fps_out))


def resample_poses(poses: torch.Tensor, fps_in: float, fps_out: float) -> torch.Tensor:
    """Resampling of ``(T, 87)`` full poses: translations linearly, angles unwrapped first so
    that a turn through +-180 degrees is interpolated the short way."""
    p = poses.detach().cpu().double().numpy().copy()
    p[:, 3:] = np.unwrap(p[:, 3:], axis=0)
    out = _interpolate(p, resample_times(len(p), fps_in, fps_out))
    out[:, 3:] = (out[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    return torch.as_tensor(out)


def mocap_motion(path: str | Path, fps: float = 25.0, *, asf: str | Path | None = None,
                 start: float = 0.0, duration: float | None = None, bvh_unit: float = 0.01,
                 progress: bool = True, **fit_options) -> Motion:
    """Real motion from an AMC (+ASF) or BVH file: joint positions are resampled to ``fps``,
    cut to ``[start, start + duration)`` seconds and retargeted to our body.  A first frame that
    is a reference pose rather than motion, and the blend from it into the motion
    (:func:`~..retarget.sources.leading_reference_frames`: CMU's BVH files begin with the
    T-pose), are left out, and ``start`` counts from the first frame of motion; the motion's
    ``source`` says so and its ``start`` counts them."""
    from ..retarget.fit import load_correspondence, retarget
    from ..retarget.sources import leading_reference_frames, load_source
    src = load_source(path, asf=asf, bvh_unit=bvh_unit)
    skip, jump = leading_reference_frames(src.positions, src.fps)
    pos = resample_positions(src.positions[skip:], src.fps, fps)
    first = int(round(start * fps))
    last = len(pos) if duration is None else min(len(pos), first + int(round(duration * fps)))
    if not 0 <= first < last:
        raise InputError(f"{path}: the clip [{start}, {start + (duration or 0)}) s is outside the "
                         f"{(len(pos) - 1) / fps:.1f} s of motion")
    res = retarget(pos[first:last], src.names, load_correspondence(src.correspondence),
                   progress=progress, **fit_options)
    skipped = (f", its first {skip} frames (a reference pose {jump:.2f} m from the next, and the blend into the "
               f"motion) left out" if skip else "")
    return Motion(res.poses, res.lengths, fps,
                  f"{Path(path).name} ({src.fps:g} Hz){skipped}, frames {first}..{last - 1} at {fps:g} Hz, "
                  f"retarget mean residual {1000 * float(res.residuals.mean()):.1f} mm", skip / src.fps + first / fps)
