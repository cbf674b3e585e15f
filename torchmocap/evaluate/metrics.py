"""3-D joint position errors (thesis 4.6): per frame mean and maximum Euclidean distance between
estimated and ground-truth joints, in millimetres.

The joints are the origins of the 28 part coordinate systems H_bp (thesis 4.6: "the joint
positions correspond to the origins of the local part coordinate systems").  Endpoints are left
out: SEH' is a focal-direction point 0.8 m in front of the face, and the fingertip / toe-tip
endpoints depend on hand and foot angles that the tracking d.o.f. sets do not estimate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..errors import InputError


def joint_errors(est_model: BodyModel, est_poses: torch.Tensor, gt_joints: torch.Tensor) -> torch.Tensor:
    """``(T, 28)`` distances (mm) between the part origins of ``est_poses (T, 87)`` on the
    estimated body and ``gt_joints (T, >= 28, 3)`` (metres; a scene's ground-truth joints, whose
    first 28 rows are the part origins and the rest endpoints)."""
    if est_poses.shape[0] != gt_joints.shape[0]:
        raise InputError(f"{est_poses.shape[0]} estimated frames but {gt_joints.shape[0]} ground-truth frames")
    J = est_model.n_parts
    est = est_model(est_poses.double()).translations
    return (est - gt_joints[:, :J].double()).norm(dim=-1) * 1000.0


@dataclass(frozen=True)
class ErrorSummary:
    """Sequence summary of per-frame joint errors (mm)."""

    frames: int
    mean: float            # mean over frames of the per-frame mean error
    median_of_means: float
    max_of_means: float
    mean_of_max: float
    max: float             # the largest single joint error of the sequence
    frac_max_le_100: float  # share of frames whose maximum joint error is <= 100 mm
    longest_run_over_100: int = 0   # most consecutive frames with a joint > 100 mm off
    last_frame_max: float = 0.0     # > 100 mm: a limb was lost and not recovered by the end

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def line(self) -> str:
        return (f"mean {self.mean:.1f} mm (median {self.median_of_means:.1f}, worst frame "
                f"{self.max_of_means:.1f}); per-frame max: mean {self.mean_of_max:.1f}, largest "
                f"{self.max:.1f}; frames with max <= 100 mm: {100 * self.frac_max_le_100:.1f} % "
                f"(longest run above: {self.longest_run_over_100} frames; last frame max "
                f"{self.last_frame_max:.0f} mm)")


def summarise(errors: torch.Tensor | np.ndarray) -> ErrorSummary:
    """Summary of ``(T, J)`` joint errors (mm)."""
    e = np.asarray(errors, dtype=float)
    means, maxs = e.mean(1), e.max(1)
    run = longest = 0
    for bad in maxs > 100.0:
        run = run + 1 if bad else 0
        longest = max(longest, run)
    return ErrorSummary(len(e), float(means.mean()), float(np.median(means)), float(means.max()),
                        float(maxs.mean()), float(maxs.max()), float((maxs <= 100.0).mean()),
                        longest, float(maxs[-1]))
