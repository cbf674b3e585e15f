"""Two-pass tracking (``torchmocap track --two-pass``): the frame range tracked forwards, then
backwards from the forward pass's estimate of its last frame, and the two passes merged.

A pass that loses a limb, or settles on a compensated body (the pelvis tilted, thighs and spine
making up for it), mostly does so for a burst of a few frames, and the pass in the other
direction, which enters the burst from its other side, often does not.  The shape error does
not tell the two apart: a forearm lost in front of the torso can fit three silhouettes better
than a pose a few centimetres off everywhere.  But a lost limb jumps into the wrong pose and out
of it again, so in every stretch where the passes' joints lie more than ``threshold`` apart the
merge keeps the pass whose joints move more smoothly there (the smaller sum of the largest joint
acceleration per frame, :func:`roughness`).

Result folder ``OUT``: as a one-pass run, except that its frames.jsonl and state.npz are the
forward pass's, and its exports (poses, BVH, CSV, stats.csv, errors, summary.json, overlay) are
the merged track's: frames taken from the backward pass are flagged ``backward`` in stats.csv,
and every frame's evaluations and seconds are those of both passes.  ``OUT/backward/`` holds the
backward pass as a result folder of its own (its track.json records ``reverse``), started from
``OUT/backward_init.npz``, the forward pass's last pose.  Until the backward pass has finished,
OUT's exports are the forward pass's (summary.json: ``two_pass.finished`` false).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ..io.poses import PoseSequence, save_pose_sequence
from .run import TrackRun, TrackSummary, follow

#: joints further apart than this (m, the largest joint distance) make the passes disagree
THRESHOLD = 0.05
#: frames either side of a disagreeing frame that join its stretch
PAD = 1


def roughness(joints: np.ndarray) -> np.ndarray:
    """``(T,)`` the largest joint acceleration ``|j(t+1) - 2 j(t) + j(t-1)|`` (m per frame^2)
    of joint positions ``joints (T, J, 3)``; 0 at the first and last frame."""
    out = np.zeros(len(joints))
    if len(joints) > 2:
        out[1:-1] = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1).max(-1)
    return out


def disagreements(a: np.ndarray, b: np.ndarray, threshold: float = THRESHOLD, pad: int = PAD) -> list[tuple[int, int]]:
    """The stretches ``[t, u)`` of frames where joint positions ``a`` and ``b (T, J, 3)`` lie
    more than ``threshold`` apart (the largest joint distance), each widened by ``pad`` frames
    either side; stretches that meet are joined."""
    apart = np.linalg.norm(a - b, axis=-1).max(-1) > threshold
    wide = apart.copy()
    for k in range(1, pad + 1):
        wide[k:] |= apart[:-k]
        wide[:-k] |= apart[k:]
    stretches, t = [], 0
    while t < len(wide):
        if not wide[t]:
            t += 1
            continue
        u = t
        while u < len(wide) and wide[u]:
            u += 1
        stretches.append((t, u))
        t = u
    return stretches


def choose_backward(forward: np.ndarray, backward: np.ndarray, threshold: float = THRESHOLD,
                    pad: int = PAD) -> np.ndarray:
    """``(T,)`` bool: the frames whose estimate the merge takes from the backward pass, given both
    passes' joint positions ``(T, J, 3)`` in frame order.  In each stretch of
    :func:`disagreements` it takes the pass of the smaller summed :func:`roughness` over the
    stretch and one frame either side (the forward pass on a tie)."""
    take = np.zeros(len(forward), bool)
    rf, rb = roughness(forward), roughness(backward)
    for t, u in disagreements(forward, backward, threshold, pad):
        lo, hi = max(t - 1, 0), min(u + 1, len(forward))
        if rb[lo:hi].sum() < rf[lo:hi].sum():
            take[t:u] = True
    return take


def merge_rows(forward: list[dict], backward: list[dict], take: np.ndarray) -> list[dict]:
    """The merged track's rows (frame order): frame t's row from the backward pass where
    ``take[t]`` (flagged ``backward``), else from the forward pass; evaluations and seconds of
    both passes.  ``forward``, ``backward``: the passes' rows of the same frames."""
    fw = sorted(forward, key=lambda r: r["frame"])
    bw = sorted(backward, key=lambda r: r["frame"])
    if [r["frame"] for r in fw] != [r["frame"] for r in bw]:
        raise ValueError("the two passes hold different frames")
    rows = []
    for f, b, use in zip(fw, bw, take):
        row = dict(b if use else f)
        row["evaluations"] = f["evaluations"] + b["evaluations"]
        row["seconds"] = f["seconds"] + b["seconds"]
        row["flags"] = list(row["flags"]) + (["backward"] if use else [])
        rows.append(row)
    return rows


def backward_pass(forward: TrackRun, dataset: str | Path, resume: bool, progress: bool) -> TrackSummary:
    """After the finished forward pass ``forward`` of ``opts.two_pass``: write its exports, track
    the range backwards into ``OUT/backward`` (resumed with ``resume``), merge, and write the
    merged exports into OUT."""
    out = forward.out
    forward.finish(overlay=False, extra={"two_pass": {"finished": False}})
    last = max(forward.rows, key=lambda r: r["frame"])
    init = out / "backward_init.npz"
    save_pose_sequence(init, PoseSequence(torch.tensor([last["pose"]], dtype=torch.float64),
                                          forward.model.lengths, forward.data.fps))
    opts = replace(forward.opts, two_pass=False, reverse=True, init=str(init), overlay=False, smooth=0)
    back = TrackRun(dataset, out / "backward", opts, resume)
    follow(back, progress, "tracking backwards")
    back.finish()
    fk = forward.tracker.fk

    def joints(rows: list[dict]) -> np.ndarray:
        x = torch.tensor([r["reduced"] for r in sorted(rows, key=lambda r: r["frame"])], dtype=torch.float64)
        return fk(x).translations.numpy()

    jf, jb = joints(forward.rows), joints(back.rows)
    take, stretches = choose_backward(jf, jb), disagreements(jf, jb)
    info = {"finished": True, "backward_frames": int(take.sum()), "disagreeing_stretches": len(stretches),
            "disagreeing_frames": int(sum(u - t for t, u in stretches)), "threshold_m": THRESHOLD,
            "backward_folder": "backward"}
    summary = forward.finish(merge_rows(forward.rows, back.rows, take), extra={"two_pass": info})
    summary.two_pass = info
    return summary
