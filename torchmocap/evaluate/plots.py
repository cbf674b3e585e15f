"""Error plots like the thesis's Figs 4.16-4.20: per-frame mean and maximum joint error of one
or more runs over time."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_errors(path: str | Path, runs: dict[str, tuple[np.ndarray, np.ndarray]], fps: float,
                first: int = 0, title: str | None = None, log: bool = False) -> None:
    """Two panels for ``runs``: label -> (per-frame mean ``(T,)``, per-frame max ``(T,)``) joint
    errors in mm (e.g. ``(e.mean(1), e.max(1))`` of :func:`.metrics.joint_errors`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for label, (mean, mx) in runs.items():
        mean, mx = np.asarray(mean), np.asarray(mx)
        t = (first + np.arange(len(mean))) / fps
        axes[0].plot(t, mean, lw=1, label=f"{label} (mean {mean.mean():.0f} mm)")
        axes[1].plot(t, mx, lw=1, label=label)
    axes[0].set_ylabel("mean joint error (mm)")
    axes[1].set_ylabel("max joint error (mm)")
    axes[1].axhline(100, color="k", lw=0.6, ls="--")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        if log:
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0)
    axes[0].legend(fontsize=7, loc="upper left")
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
