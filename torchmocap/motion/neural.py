"""Neural motion models over motion snippets, the learned counterparts of the graph
(``training/`` trains them with Lightning; loading needs only torch).

:class:`SnippetMLP` maps a snippet ``(s * 28 * 3,)`` (eqs 6.1-6.4, metres, the snippet frame of
its newest pose, :mod:`.snippets`) to either the motion to the next kept pose, i.e. that pose's 28
joints minus the newest pose's joints, in that frame (``kind = "next_pose"``, 84 outputs; add them to the
newest pose, :func:`newest_pose`), or class logits (``kind = "activity"``).  Inputs are standardised
with the training set's mean and std, stored with the weights.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import FormatError, InputError
from .snippets import N_JOINTS, JointTrack, track_snippets

FORMAT = "torchmocap-snippet-mlp-1"
KINDS = ("next_pose", "activity")


class SnippetMLP(nn.Module):
    """``(N, d)`` snippets -> ``(N, out)``: standardise, then hidden layers with ReLU and dropout."""

    def __init__(self, dim: int, out: int, hidden: tuple[int, ...] = (256, 256), dropout: float = 0.1):
        super().__init__()
        layers, width = [], dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU(), nn.Dropout(dropout)]
            width = h
        layers.append(nn.Linear(width, out))
        self.net = nn.Sequential(*layers)
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.config = {"dim": dim, "out": out, "hidden": list(hidden), "dropout": dropout}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.mean) / self.std)


def next_pose_pairs(track: JointTrack, s: int = 7, min_move: float = 0.02,
                    frame: str = "pelvis") -> tuple[np.ndarray, np.ndarray]:
    """``(snippets (K-1, d), targets (K-1, 84))``: every kept frame's snippet and the next kept
    pose's joints in the snippet frame of the snippet's newest pose (metres)."""
    from .snippets import pelvis_offsets, snippet_rotations
    kept, snips, _ = track_snippets(track, s, min_move, frame=frame)
    pos = np.asarray(track.positions, np.float64)[kept]
    R = snippet_rotations(pos, pelvis_offsets(), frame)
    nxt = np.einsum("tja,tab->tjb", pos[1:] - pos[:-1, :1], R[:-1])       # R_t^T (p_{t+1} - o_t)
    return snips[:-1], nxt.reshape(len(nxt), N_JOINTS * 3).astype(np.float32)


def newest_pose(snippets: np.ndarray) -> np.ndarray:
    """``(N, 84)`` the newest pose's joints of flat snippets ``(N, s * 84)``."""
    return np.asarray(snippets)[:, -N_JOINTS * 3:]


def save_checkpoint(path: str | Path, model: SnippetMLP, kind: str, meta: dict) -> None:
    """Weights + architecture + ``meta`` (classes, settings, metrics) in one torch file."""
    if kind not in KINDS:
        raise InputError(f"kind must be one of {KINDS}, got {kind!r}")
    torch.save({"format": FORMAT, "kind": kind, "config": model.config, "state": model.state_dict(),
                "meta": meta}, path)


def load_checkpoint(path: str | Path) -> tuple[SnippetMLP, str, dict]:
    """``(model in eval mode, kind, meta)``; raises :class:`FormatError` naming the file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} not found")
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
        if d.get("format") != FORMAT:
            raise ValueError(f"format {d.get('format')!r}, expected {FORMAT!r}")
        cfg = d["config"]
        model = SnippetMLP(cfg["dim"], cfg["out"], tuple(cfg["hidden"]), cfg["dropout"])
        model.load_state_dict(d["state"])
    except Exception as e:            # any unpickling / key / shape problem is a bad file
        raise FormatError(path, f"not a torchmocap snippet-model checkpoint ({type(e).__name__}: {e})") from None
    return model.eval(), d["kind"], d["meta"]
