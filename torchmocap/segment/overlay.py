"""The tracked model over the camera footage it was tracked from: one video, cameras tiled.

A track of a mask folder written by ``torchmocap segment`` knows its footage: the folder's
``segment.json`` names the inputs, offsets, first frame, scale and calibration, so frame t of
the track is read, undistorted and scaled exactly as it was segmented.  The model's silhouette
is drawn tinted with its outline on top.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..io.calibration import load_cameras
from ..io.masks import open_dataset
from ..io.video import open_sources
from ..render.overlay import OverlayVideo
from ..track.silhouettes import TrackSilhouettes
from .run import fit_sizes, undistorter

TINT = np.array([40, 40, 230], np.float32)      # BGR red


def footage_panel(frame: np.ndarray, model: np.ndarray, label: str | None = None) -> np.ndarray:
    """A BGR frame with the model silhouette ``model (H, W)`` tinted and outlined."""
    img = frame.astype(np.float32)
    img[model] = 0.6 * img[model] + 0.4 * TINT
    img = img.astype(np.uint8)
    contours, _ = cv2.findContours(model.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, (0, 0, 255), 1, cv2.LINE_AA)
    if label:
        cv2.putText(img, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 200, 255), 1, cv2.LINE_AA)
    return img


def footage_overlay(run: str | Path, out: str | Path | None = None, progress: bool = True) -> Path:
    """Write ``out`` (default ``RUN/overlay_footage.mp4``) for the track in ``run``."""
    from tqdm import tqdm
    run = Path(run)
    if not (run / "track.json").exists():
        raise FileNotFoundError(f"{run / 'track.json'} not found: give a folder written by torchmocap track")
    meta = json.loads((run / "track.json").read_text())
    dataset = Path(meta["dataset"])
    seg_path = dataset / "segment.json"
    if not seg_path.exists():
        raise InputError(f"{dataset} was not written by torchmocap segment (no segment.json): its footage is unknown")
    seg = json.loads(seg_path.read_text())
    data = open_dataset(dataset, meta["fps"])
    body = TrackSilhouettes(run, data.cameras, 0)
    sources = open_sources(seg["videos"], seg["offsets"], seg["scale"])
    originals = fit_sizes(load_cameras(seg["calibration"]), sources, seg.get("cropped", False))
    undistort = [undistorter(c.scaled(seg["scale"]) if seg["scale"] != 1.0 else c) for c in originals]
    first = seg["start"] + body.first
    n = len(body.poses)
    readers = [s.read(first, first + n) for s in sources]
    out = run / "overlay_footage.mp4" if out is None else Path(out)
    video = OverlayVideo(out, meta["fps"])
    try:
        for i in tqdm(range(n), desc="overlay", unit="frame", disable=not progress):
            panels = [footage_panel(undistort[c](next(rd)), body.mask(body.first + i, c), cam.name)
                      for c, (cam, rd) in enumerate(zip(data.cameras, readers))]
            H = max(p.shape[0] for p in panels)
            panels = [np.pad(p, ((0, H - p.shape[0]), (0, 2), (0, 0)), constant_values=60) for p in panels]
            video.write(np.concatenate(panels, 1))
    finally:
        video.close()
    return out
