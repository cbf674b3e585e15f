"""Synthetic labelled activities for the motion-graph and recognition tests: periodic motions
of the built-in body, placed anywhere in the room and facing any direction."""
from __future__ import annotations

import math

import numpy as np
import torch

from torchmocap.body import BodyModel
from torchmocap.motion.snippets import JointTrack

KINDS = ("step", "wave", "bow")


def activity_poses(model: BodyModel, kind: str, frames: int, fps: float = 25.0, phase: float = 0.0,
                   heading: float = 0.0, position=(0.0, 0.0), rate: float = 1.0) -> torch.Tensor:
    """``(frames, 87)`` poses of one periodic activity: stepping in place, waving both arms, or
    bowing (the trunk bends forward and back)."""
    t = model.tables
    tt = torch.arange(frames, dtype=torch.float64) / fps
    p = torch.zeros(frames, model.full_dim, dtype=torch.float64)

    def put(part, axis, values):
        p[:, 3 + 3 * t.part_index(part) + "tnb".index(axis)] = values

    w = 2 * math.pi * 0.8 * rate
    s = torch.sin(w * tt + phase)
    if kind == "step":
        for side, ph in (("L", 0.0), ("R", math.pi)):
            lift = torch.clamp(torch.sin(w * tt + phase + ph), min=0)
            put(f"OS{side}", "b", 0.9 * lift)
            put(f"US{side}", "n", 1.4 * lift)
    elif kind == "wave":
        for side in ("L", "R"):
            put(f"OA{side}", "b", 1.2 + 0.5 * s)
            put(f"UA{side}", "n", -0.8 * (1 + s) / 2)
    elif kind == "bow":
        bend = (1 - torch.cos(w * tt + phase)) / 2
        for part in ("ULW", "OLW", "UBW", "OBW"):
            put(part, "n", 0.35 * bend)
    else:
        raise ValueError(kind)
    p[:, 0], p[:, 1] = position
    p[:, 3] = heading
    p[:, 2] = 0.95
    return p


def labelled_track(model: BodyModel, segments, fps: float = 25.0, noise: float = 0.0, seed: int = 0,
                   heading: float = 0.0, position=(0.0, 0.0), name: str = "synthetic"):
    """A track made of ``segments`` [(kind, seconds, phase)] and its per-frame labels."""
    poses, labels = [], []
    for kind, seconds, phase in segments:
        n = int(round(seconds * fps))
        poses.append(activity_poses(model, kind, n, fps, phase, heading, position))
        labels += [kind] * n
    track = JointTrack.from_poses(model, torch.cat(poses), fps, name)
    if noise:
        rng = np.random.default_rng(seed)
        track = JointTrack(track.positions + rng.normal(0, noise, track.positions.shape), fps, name)
    return track, np.array(labels)
