"""ChArUco calibration boards: the board definition (caliscope's ``charuco.toml``) and corner
detection in one image.

Detection tries the image as it is and mirrored left-right: a board printed on both sides shows
its back to some cameras as the mirror image of the front (caliscope's 4-camera session: camera 1
sees only the back).  A corner found in the mirrored image is mapped back to the original image
columns, and keeps its id: the back's corner k lies on the same physical point as the front's.
``inverted`` boards (white markers on black) are detected in the inverted grey image.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import FormatError

_UNITS = {"inch": 0.0254, "cm": 0.01, "mm": 0.001, "m": 1.0}


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``columns`` x ``rows`` squares of ``square`` metres, markers of
    ``marker`` metres from the OpenCV ``dictionary``; ``inverted``: white markers on black."""

    columns: int
    rows: int
    square: float
    marker: float
    dictionary: str = "DICT_4X4_1000"
    inverted: bool = False
    legacy_pattern: bool = False

    @classmethod
    def from_toml(cls, path: str | Path) -> "BoardSpec":
        """caliscope's ``charuco.toml`` (columns, rows, board_width/height and units or
        square_size_override_cm, aruco_scale, dictionary, inverted, legacy_pattern)."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"board file {path} not found")
        try:
            d = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise FormatError(path, f"not TOML: {e}") from None
        for k in ("columns", "rows"):
            if not isinstance(d.get(k), int) or d[k] < 2:
                raise FormatError(path, f"{k} must be an integer >= 2", field=k)
        if d.get("square_size_override_cm"):
            square = float(d["square_size_override_cm"]) / 100
        else:
            unit = _UNITS.get(str(d.get("units", "inch")))
            if unit is None or "board_width" not in d:
                raise FormatError(path, "needs square_size_override_cm or board_width with units "
                                  f"({', '.join(_UNITS)})")
            square = float(d["board_width"]) * unit / d["columns"]
        scale = float(d.get("aruco_scale", 0.75))
        if not 0 < scale < 1:
            raise FormatError(path, f"aruco_scale must be in (0, 1), got {scale}", field="aruco_scale")
        name = str(d.get("dictionary", "DICT_4X4_1000"))
        if not hasattr(cv2.aruco, name):
            raise FormatError(path, f"unknown ArUco dictionary {name!r}", field="dictionary")
        return cls(d["columns"], d["rows"], square, square * scale, name, bool(d.get("inverted", False)),
                   bool(d.get("legacy_pattern", False)))

    def cv_board(self):
        board = cv2.aruco.CharucoBoard((self.columns, self.rows), self.square, self.marker,
                                       cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)))
        board.setLegacyPattern(self.legacy_pattern)
        return board

    @property
    def corners(self) -> np.ndarray:
        """``(K, 3)`` the inner chessboard corners in the board frame (metres, z = 0)."""
        return np.asarray(self.cv_board().getChessboardCorners(), np.float64).reshape(-1, 3)


class BoardDetector:
    """ChArUco corners of one board in grey images.  ``min_corners``: fewer is no detection."""

    def __init__(self, spec: BoardSpec, min_corners: int = 6):
        self.spec = spec
        self.min_corners = int(min_corners)
        self._det = cv2.aruco.CharucoDetector(spec.cv_board())

    def _detect(self, grey: np.ndarray):
        corners, ids, _, _ = self._det.detectBoard(grey)
        if ids is None or len(ids) < self.min_corners:
            return None
        return ids.reshape(-1).astype(np.int64), corners.reshape(-1, 2).astype(np.float64)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``(ids (n,), pixels (n, 2))`` of the corners seen in ``image`` (grey or BGR), or None.
        The side (front, or the mirrored back) with more corners wins."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if self.spec.inverted:
            grey = 255 - grey
        front = self._detect(np.ascontiguousarray(grey))
        back = self._detect(np.ascontiguousarray(grey[:, ::-1]))
        if back is not None:
            back = (back[0], np.c_[grey.shape[1] - 1 - back[1][:, 0], back[1][:, 1]])
        found = [d for d in (front, back) if d is not None]
        return max(found, key=lambda d: len(d[0])) if found else None
