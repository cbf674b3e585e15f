"""Recognition metrics and reports: confusion matrices (PNG, thesis Figs 6.9-6.11) and
per-class precision / recall tables (Tables 6.1-6.3).

Frames whose true class was absent from training are scored as correct when predicted
``unknown``; the confusion matrix keeps them as their own rows so a reader sees where they went.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .activity import UNKNOWN


@dataclass(frozen=True)
class Report:
    """``rows``: true classes (known ones first, then classes absent from training);
    ``cols``: predicted classes (the known ones and ``unknown``); ``confusion (R, C)`` frame
    counts."""

    rows: list[str]
    cols: list[str]
    confusion: np.ndarray
    known: list[str]

    @property
    def frames(self) -> int:
        return int(self.confusion.sum())

    def _correct(self) -> np.ndarray:
        """Per row, the frames counted correct."""
        target = [self.cols.index(r) if r in self.known else self.cols.index(UNKNOWN) for r in self.rows]
        return self.confusion[np.arange(len(self.rows)), target]

    @property
    def accuracy(self) -> float:
        return float(self._correct().sum() / max(self.frames, 1))

    @property
    def known_accuracy(self) -> float:
        m = np.array([r in self.known for r in self.rows])
        n = self.confusion[m].sum()
        return float(self._correct()[m].sum() / n) if n else float("nan")

    @property
    def absent_frames(self) -> int:
        m = np.array([r not in self.known for r in self.rows])
        return int(self.confusion[m].sum())

    @property
    def absent_as_unknown(self) -> float:
        m = np.array([r not in self.known for r in self.rows])
        n = self.confusion[m].sum()
        return float(self._correct()[m].sum() / n) if n else float("nan")

    def precision_recall(self) -> dict[str, tuple[float, float, int]]:
        """{class: (precision, recall, true frames)} for the predicted classes (``unknown``'s
        true frames are those of absent classes)."""
        out = {}
        for c in self.cols:
            j = self.cols.index(c)
            truth_rows = [i for i, r in enumerate(self.rows) if (r == c if c != UNKNOWN else r not in self.known)]
            tp = self.confusion[truth_rows, j].sum() if truth_rows else 0
            pred = self.confusion[:, j].sum()
            true = self.confusion[truth_rows].sum() if truth_rows else 0
            out[c] = (float(tp / pred) if pred else float("nan"), float(tp / true) if true else float("nan"), int(true))
        return out

    def summary(self) -> dict:
        return {"frames": self.frames, "accuracy": self.accuracy, "known_accuracy": self.known_accuracy,
                "absent_frames": self.absent_frames, "absent_as_unknown": self.absent_as_unknown,
                "precision_recall": self.precision_recall()}

    def markdown(self, title: str) -> str:
        lines = [f"## {title}", "", f"frame accuracy {100 * self.accuracy:.1f} % over {self.frames} frames", "",
                 "| class | precision | recall | true frames |", "|---|---|---|---|"]
        for c, (p, r, n) in self.precision_recall().items():
            lines.append(f"| {c} | {_pct(p)} | {_pct(r)} | {n} |")
        lines += ["", "confusion (rows: truth, columns: prediction)", "",
                  "| | " + " | ".join(self.cols) + " |", "|---" * (len(self.cols) + 1) + "|"]
        for r, row in zip(self.rows, self.confusion):
            lines.append(f"| {r} | " + " | ".join(str(int(v)) for v in row) + " |")
        return "\n".join(lines)


def _pct(v: float) -> str:
    return "-" if v != v else f"{100 * v:.1f} %"


def classification_report(truth, pred, classes: list[str]) -> Report:
    """Confusion of per-frame labels ``truth`` and ``pred`` (same length); ``classes``: the
    recognizer's columns (known classes + ``unknown``)."""
    truth, pred = np.asarray(truth).astype(str), np.asarray(pred).astype(str)
    if truth.shape != pred.shape:
        raise InputError(f"{len(truth)} true labels but {len(pred)} predictions")
    cols = list(classes)
    if UNKNOWN not in cols:
        cols.append(UNKNOWN)
    known = [c for c in cols if c != UNKNOWN]
    extra = sorted(set(pred) - set(cols))
    if extra:
        raise InputError(f"predictions {extra} are not among the classes {cols}")
    rows = [c for c in known if c in set(truth)] + sorted(set(truth) - set(known))
    conf = np.zeros((len(rows), len(cols)), dtype=np.int64)
    ri = {r: i for i, r in enumerate(rows)}
    ci = {c: j for j, c in enumerate(cols)}
    for t, p in zip(truth, pred):
        conf[ri[t], ci[p]] += 1
    return Report(rows, cols, conf, known)


def plot_confusion(path: str | Path, rep: Report, title: str) -> None:
    """Row-normalised confusion matrix as a PNG (counts written in the cells)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    norm = rep.confusion / np.maximum(rep.confusion.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1.1 * len(rep.cols) + 2.5, 0.7 * len(rep.rows) + 2))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(rep.cols)), rep.cols, rotation=45, ha="right")
    ax.set_yticks(range(len(rep.rows)), [r if r in rep.known else f"{r} (absent)" for r in rep.rows])
    for i in range(len(rep.rows)):
        for j in range(len(rep.cols)):
            if rep.confusion[i, j]:
                ax.text(j, i, f"{100 * norm[i, j]:.0f}", ha="center", va="center",
                        color="white" if norm[i, j] > 0.5 else "black", fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"{title}\nframe accuracy {100 * rep.accuracy:.1f} %", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
