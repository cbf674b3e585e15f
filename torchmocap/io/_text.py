"""Helpers shared by the text-format readers: numbered lines and number parsing with errors
that name the file and line."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError

# y-up (BVH, ASF/AMC, TRC convention) -> our z-up world: (x, y, z) -> (x, -z, y)
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


def read_text(path: str | Path) -> str:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} not found")
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        return path.read_text(encoding="latin-1")


def floats(path, tokens, line: int, what: str) -> np.ndarray:
    try:
        a = np.array(tokens, dtype=float)
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise FormatError(path, f"{what}: {bad!r} is not a number", line=line) from None
    if not np.isfinite(a).all():
        raise FormatError(path, f"{what}: non-finite value", line=line)
    return a


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False
