"""Two-pass tracking (``torchmocap track --two-pass``): the frame range tracked forwards, then
backwards from the forward pass's estimate of its last frame, and the two passes merged.

A pass that loses a limb, or settles on a compensated body (the pelvis tilted, thighs and spine
making up for it), mostly does so for a burst of a few frames, and the pass in the other
direction, which enters the burst from its other side, often does not.  The shape error does
not tell the two apart: a forearm lost in front of the torso can fit three silhouettes better
than a pose a few centimetres off everywhere.  But a lost limb jumps into the wrong pose and out
of it again.  So the merged track is the path through the two passes whose joints move most
smoothly: the least sum over its frames of the largest joint acceleration
(:func:`smoothest_path`), free to switch from one pass to the other at any frame of the
stretches where they disagree (joints over ``THRESHOLD`` apart, widened by ``PAD`` frames;
:func:`disagreements`) and keeping the forward pass elsewhere, where the two differ by little
more than their noise.  Where one pass jumps and the other does not, the path stays with the
smooth one.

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


def smoothest_path(tracks: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """``(T,)`` int: which of K tracks each frame takes, given their joint positions ``tracks
    (K, T, J, 3)`` in frame order: of all K^T paths that may switch track at any frame, the one
    whose own joint positions have the least sum over frames of the largest joint acceleration
    ``|j(t+1) - 2 j(t) + j(t-1)|`` (m per frame^2; none at the first and last frame).  Dynamic programming over the pairs of consecutive choices (the
    acceleration at frame t depends on the choices at t - 1, t and t + 1): O(T K^3 J).  Ties go
    to the lower index (the forward pass).  ``allowed (K, T)`` bool: the choices a path may make
    (default all; track 0 must be allowed everywhere)."""
    tracks = np.asarray(tracks, dtype=float)
    k, n = tracks.shape[:2]
    if n < 3:
        return np.zeros(n, int)
    barred = np.zeros((k, n)) if allowed is None else np.where(allowed, 0.0, np.inf)
    cost = barred[:, 0, None] + barred[None, :, 1]   # [choice at t - 1, choice at t], from t = 1
    back = []
    for t in range(1, n - 1):
        # acc[a, b, c]: the largest joint acceleration at t with choices a, b, c at t - 1, t, t + 1
        d = (tracks[None, None, :, t + 1] - 2 * tracks[None, :, None, t] + tracks[:, None, None, t - 1])
        total = cost[:, :, None] + np.linalg.norm(d, axis=-1).max(-1) + barred[None, None, :, t + 1]
        arg = total.argmin(0)                     # the best choice at t - 1 for each (b, c)
        cost = np.take_along_axis(total, arg[None], 0)[0]
        back.append(arg)
    b, c = np.unravel_index(int(cost.argmin()), cost.shape)
    path = [c, b]
    for arg in reversed(back):
        b, c = arg[b, c], b
        path.append(b)
    return np.array(path[::-1], int)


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
    stretches = disagreements(jf, jb)
    apart = np.zeros(len(jf), bool)
    for t, u in stretches:
        apart[t:u] = True
    take = smoothest_path(np.stack([jf, jb]), np.stack([np.ones_like(apart), apart])) == 1
    info = {"finished": True, "backward_frames": int(take.sum()), "disagreeing_stretches": len(stretches),
            "disagreeing_frames": int(sum(u - t for t, u in stretches)), "threshold_m": THRESHOLD,
            "backward_folder": "backward"}
    summary = forward.finish(merge_rows(forward.rows, back.rows, take), extra={"two_pass": info})
    summary.two_pass = info
    return summary
