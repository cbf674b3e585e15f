"""Exceptions raised for bad input, and the one shape-check helper every module uses."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch


class TorchmocapError(Exception):
    """Base class of every error torchmocap raises on purpose."""


class InputError(TorchmocapError, ValueError):
    """Input data (arrays, parameters, configuration) is invalid."""


class ShapeError(InputError):
    """A tensor or array does not have the expected shape."""


class FormatError(InputError):
    """A file is malformed.  The message names the file and, where known, line and field."""

    def __init__(self, path: str | Path | None, message: str, *, line: int | None = None,
                 field: str | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field
        where = self.path or "<input>"
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field {field!r}"
        super().__init__(f"{where}: {message}")


def check_shape(name: str, x: torch.Tensor, shape: Sequence[int | None]) -> None:
    """Raise :class:`ShapeError` unless ``x.shape`` matches ``shape`` (``None`` = any size).

    A leading ``...`` is not supported on purpose: callers state the full shape they expect.
    """
    if x.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def check_finite(name: str, x: torch.Tensor) -> None:
    """Raise :class:`InputError` if ``x`` holds NaN or infinite values, naming the first one."""
    bad = ~torch.isfinite(x)
    if bool(bad.any()):
        idx = tuple(int(i) for i in torch.nonzero(bad)[0])
        raise InputError(f"{name} contains a non-finite value ({x[idx].item()}) at index {idx}")
