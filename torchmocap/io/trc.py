"""TRC marker files (OpenSim / Pose2Sim): tab-separated, 5 header lines, one row per frame."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ._text import Y_UP_TO_Z_UP, floats, read_text


@dataclass(frozen=True)
class TRCData:
    """Markers ``positions (T, M, 3)`` in metres in the file's own (usually y-up) frame;
    NaN where a marker is missing.  ``frames (T,)``, ``times (T,)``."""

    names: tuple[str, ...]
    positions: np.ndarray
    fps: float
    frames: np.ndarray
    times: np.ndarray

    def positions_z_up(self, convention: str = "pose2sim") -> np.ndarray:
        """Positions in a z-up world.  TRC files are y-up; ``pose2sim`` undoes Pose2Sim's
        axis cycle (file (x, y, z) = world (y, z, x), so its calibration's world frame is
        recovered), ``opensim`` maps (x, y, z) -> (x, -z, y)."""
        if convention == "pose2sim":
            return self.positions[..., [2, 0, 1]]
        if convention == "opensim":
            return self.positions @ Y_UP_TO_Z_UP.T
        raise ValueError(f"unknown TRC convention {convention!r} (pose2sim or opensim)")


_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


def read_trc(path: str | Path) -> TRCData:
    path = Path(path)
    lines = read_text(path).splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise FormatError(path, "not a TRC file (first line must start with PathFileType)", line=1)
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    if len(vals) < len(keys):
        raise FormatError(path, "header values line is shorter than the header keys line", line=3)
    header = dict(zip((k.strip() for k in keys), (v.strip() for v in vals)))
    try:
        fps = float(header["DataRate"])
        n_markers = int(header["NumMarkers"])
        unit = header.get("Units", "m")
    except (KeyError, ValueError) as e:
        raise FormatError(path, f"bad or missing header value ({e})", line=3) from None
    if unit not in _UNITS:
        raise FormatError(path, f"unknown unit {unit!r}", line=3, field="Units")
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    if len(names) != n_markers:
        raise FormatError(path, f"header says {n_markers} markers, the names line has {len(names)}", line=4)
    rows = []
    for i, ln in enumerate(lines[5:], start=6):
        if not ln.strip():
            continue
        tok = ln.split("\t")
        if len(tok) < 2 + 3 * n_markers:
            tok = tok + [""] * (2 + 3 * n_markers - len(tok))
        tok = [t if t.strip() else "nan" for t in tok[:2 + 3 * n_markers]]
        try:
            rows.append(np.array(tok, dtype=float))
        except ValueError:
            floats(path, tok, i, "marker data")  # raises with the offending token
    if not rows:
        raise FormatError(path, "no data rows")
    data = np.stack(rows)
    pos = data[:, 2:].reshape(len(rows), n_markers, 3) * _UNITS[unit]
    return TRCData(tuple(names), pos, fps, data[:, 0].astype(int), data[:, 1])


def write_trc(path: str | Path, names, positions: np.ndarray, fps: float) -> None:
    """Write ``positions (T, M, 3)`` (metres, the file's frame) as a TRC file."""
    positions = np.asarray(positions, dtype=float)
    T, M, _ = positions.shape
    if len(names) != M:
        raise FormatError(path, f"{len(names)} marker names for {M} markers")
    p = Path(path)
    head = [f"PathFileType\t4\t(X/Y/Z)\t{p.name}",
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
            f"{fps:g}\t{fps:g}\t{T}\t{M}\tm\t{fps:g}\t1\t{T}",
            "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
            "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(M))]
    body = [f"{t + 1}\t{t / fps:.6f}\t" + "\t".join("" if np.isnan(v) else f"{v:.6f}" for v in positions[t].reshape(-1))
            for t in range(T)]
    p.write_text("\n".join(head + body) + "\n")
