"""Per-frame activity labels: ``frame,label`` CSV files (the mocap6 annotation of the CMU
exercise sessions: 1-based frame numbers of the source recording, one row per frame), and
their resampling onto the frames of a track at another frame rate."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import FormatError


def read_frame_labels(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(frames (n,) int, labels (n,) str)`` of a ``frame,label`` CSV; frames must increase."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"label file {path} not found")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or [h.strip() for h in rows[0][:2]] != ["frame", "label"]:
        raise FormatError(path, "header must be frame,label", line=1)
    frames, labels = [], []
    for i, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        if len(r) != 2:
            raise FormatError(path, f"expected 2 columns, got {len(r)}", line=i)
        try:
            frames.append(int(r[0]))
        except ValueError:
            raise FormatError(path, f"frame {r[0]!r} is not an integer", line=i) from None
        labels.append(r[1].strip())
    frames = np.array(frames, dtype=np.int64)
    if len(frames) == 0:
        raise FormatError(path, "no label rows")
    if (np.diff(frames) <= 0).any():
        raise FormatError(path, f"frame numbers must increase (row {int(np.argmax(np.diff(frames) <= 0)) + 3})")
    return frames, np.array(labels, dtype=str)


def labels_at_rate(frames: np.ndarray, labels: np.ndarray, source_fps: float, fps: float, n: int,
                   *, first_frame: int = 1, start: float = 0.0, path: str | Path | None = None) -> np.ndarray:
    """``(n,)`` labels of the frames ``t = 0..n-1`` of a track at ``fps`` that begins ``start``
    seconds into the source recording: the label of source frame
    ``first_frame + round((start + t / fps) * source_fps)``.  Raises :class:`FormatError` if the
    labels do not cover the track."""
    src = first_frame + np.round((start + np.arange(n) / fps) * source_fps).astype(np.int64)
    pos = np.searchsorted(frames, src)
    ok = (pos < len(frames)) & (frames[np.minimum(pos, len(frames) - 1)] == src)
    if not ok.all():
        bad = int(src[~ok][0])
        raise FormatError(path, f"no label for source frame {bad} (labels cover frames "
                          f"{int(frames[0])}..{int(frames[-1])}, the track needs {int(src[0])}..{int(src[-1])})")
    return labels[pos]
