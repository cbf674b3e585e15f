"""Loading source skeletons for retargeting: joint positions in our z-up world, metres."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io._text import Y_UP_TO_Z_UP
from ..io.asf_amc import amc_positions, read_amc, read_asf
from ..io.bvh import read_bvh
from ..io.trc import read_trc


@dataclass(frozen=True)
class SourceMotion:
    """``positions (T, S, 3)`` (m, z-up), joint ``names``, ``fps`` and the default
    correspondence name for this kind of file."""

    positions: np.ndarray
    names: tuple[str, ...]
    fps: float
    correspondence: str


#: m/s no joint of a person reaches (a baseball pitcher's hand: about 40): a first frame that
#: far from the second is a reference pose, not motion
REFERENCE_JUMP_SPEED = 50.0
#: after a reference pose, the frames that blend from it into the motion move a joint faster
#: than this (m/s; the CMU kicks' fastest foot moves at up to 15.5 m/s after the blend)
BLEND_SPEED = 16.0


def leading_reference_frames(positions: np.ndarray, fps: float) -> tuple[int, float]:
    """``(k, jump)``: the first k frames of ``positions (T, S, 3)`` (m) are not motion, and
    ``jump`` (m) is the largest joint displacement from the first frame to the second.  k = 0
    unless the first frame is a reference pose (some joint would have to move faster than
    :data:`REFERENCE_JUMP_SPEED` to reach the second frame); then k counts it and the frames
    after it that still move a joint faster than :data:`BLEND_SPEED`, the blend into the motion.
    CMU's BVH files begin so: the T-pose of the skeleton's definition, 0.6-0.8 m from the
    motion at the hands, then about 3 frames of blend at 120 Hz."""
    if len(positions) < 2:
        return 0, 0.0
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(-1)      # (T - 1,) m per frame
    if steps[0] * fps <= REFERENCE_JUMP_SPEED:
        return 0, 0.0
    k = 1
    while k < len(steps) and steps[k] * fps > BLEND_SPEED:
        k += 1
    return k, float(steps[0])


def load_source(path: str | Path, asf: str | Path | None = None, bvh_unit: float = 0.01,
                stride: int = 1) -> SourceMotion:
    """Read an AMC (with its ASF), a BVH or a TRC marker file (Pose2Sim's keypoints, in the
    world frame of its calibration); every ``stride``-th frame."""
    path = Path(path)
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    if path.suffix.lower() == ".amc":
        if asf is None:
            cands = sorted(path.parent.glob(path.stem.split("_")[0] + ".asf"))
            if not cands:
                raise InputError(f"{path}: give the ASF skeleton file (none found next to it)")
            asf = cands[0]
        skel = read_asf(asf)
        motion = read_amc(path, skel)
        pos = amc_positions(skel, motion)[::stride]
        return SourceMotion(pos @ Y_UP_TO_Z_UP.T, skel.names, 120.0 / stride, "cmu_asf")
    if path.suffix.lower() == ".bvh":
        m = read_bvh(path)
        pos = m.positions(bvh_unit)[::stride]
        return SourceMotion(pos @ Y_UP_TO_Z_UP.T, m.names, m.fps / stride, "cmu_bvh")
    if path.suffix.lower() == ".trc":
        t = read_trc(path)
        return SourceMotion(t.positions_z_up("pose2sim")[::stride], t.names, t.fps / stride, "pose2sim")
    raise InputError(f"{path}: unknown mocap format (expected .amc, .bvh or .trc)")
