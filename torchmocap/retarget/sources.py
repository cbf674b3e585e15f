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


def reference_jump(positions: np.ndarray, fps: float) -> float:
    """The largest joint displacement (m) from the first to the second frame of ``positions
    (T, S, 3)`` where it is too far for a person to move in one frame (faster than
    :data:`REFERENCE_JUMP_SPEED`), else 0.  CMU's BVH conversions begin with such a frame: the
    T-pose of the skeleton's definition, about 1 m from the motion's first pose at the hands."""
    if len(positions) < 2:
        return 0.0
    jump = float(np.linalg.norm(positions[1] - positions[0], axis=-1).max())
    return jump if jump * fps > REFERENCE_JUMP_SPEED else 0.0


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
