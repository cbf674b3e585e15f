"""The segmentation job: synchronised camera inputs + calibration -> a mask folder that
``torchmocap track`` reads (:mod:`torchmocap.io.masks`)::

    OUT/cameras.toml             the calibration, scaled to the segmented resolution
    OUT/masks/<cam>/NNNNNN.png   foreground masks
    OUT/images/<cam>/NNNNNN.png  the (undistorted, scaled) colour frames, for the appearance
                                 model of ``track --environment``
    OUT/segment.json             the settings; a re-run with the same settings keeps every mask
                                 already written (masks are cached), other settings are refused

The background model learns from ``background`` inputs (empty-scene recordings, one per camera)
or, without them, from the first ``learn_frames`` frames of the inputs themselves (the subject
must then move through them).  Footage whose subject never leaves a spot for long leaves a
"ghost" of the subject in a model learned from it; ``exclude_track`` (a track of an earlier
segmentation of the same footage) cuts the tracked body's silhouette, dilated by
``exclude_margin`` px, out of every learning frame, so that the model learns only what the
body did not cover (segment, track, segment again with the track excluded, track again).

Lens distortion: the silhouette rasteriser is a pinhole model, so frames of a camera with
distortion are undistorted (``cv2.initUndistortRectifyMap`` with the same K) before
segmentation, and ``cameras.toml`` holds those cameras with zero distortion.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..io.calibration import load_cameras, write_toml_calibration
from ..io.scene import frame_name
from ..io.video import open_sources
from .background import METHODS, clean_mask, make_background


@dataclass(frozen=True)
class SegmentOptions:
    """See ``torchmocap segment --help``."""

    method: str = "codebook"
    start: int = 0
    stop: int | None = None
    scale: float = 1.0
    offsets: tuple[int, ...] | None = None
    learn_frames: int = 50
    shadows: bool = True
    open_px: int = 3
    close_px: int = 7
    min_area: int = 50
    cropped: bool = False
    eps: float = 15.0
    brightness: tuple[float, float] = (0.6, 1.25)
    exclude_track: str | None = None
    exclude_margin: int = 10


CROP_TOLERANCE = 16         # px: an H.264 frame is coded in 16-px macroblocks and cropped after


def fit_sizes(cams: list, sources: list, cropped: bool, what: str = "frames") -> list:
    """The cameras with each one's size checked against its input's decoded frames.

    A size mismatch is an error, except with ``cropped``: frames up to ``CROP_TOLERANCE`` px
    narrower or shorter than the calibration are taken as the calibrated image cropped at its
    right/bottom edge (how H.264 stores a 1080-px side as 1088 px and crops 8), so the camera
    keeps its intrinsics and takes the decoded size.  Pixel (u, v) then means the same ray in
    both.  Pose2Sim's demo needs this for cam01/cam02 (1080 px decoded, 1088 px calibrated).
    """
    fitted = []
    for cam, src in zip(cams, sources):
        (w, h), (cw, ch) = src.native_size, cam.size
        if (w, h) == (cw, ch):
            fitted.append(cam)
            continue
        small = 0 <= cw - w <= CROP_TOLERANCE and 0 <= ch - h <= CROP_TOLERANCE
        if cropped and small:
            fitted.append(replace(cam, size=(w, h)))
            continue
        hint = (" If the frames are the calibrated image cropped at its right/bottom edge (H.264 crops "
                f"up to {CROP_TOLERANCE} px), pass --cropped-frames." if small else "")
        raise InputError(f"{src.path}: {what} are {w}x{h} but camera {cam.name!r} is calibrated at {cw}x{ch}.{hint}")
    return fitted


def tracked_body(run: str | Path, settings: dict, cameras: list, margin: int):
    """The silhouettes (:class:`~..track.silhouettes.TrackSilhouettes`, numbered by footage
    frame) of ``run``, a track of a mask folder that ``segment`` wrote from the same inputs and
    offsets as ``settings``, drawn into ``cameras`` (those of the new segmentation)."""
    from ..track.silhouettes import TrackSilhouettes
    body = TrackSilhouettes(run, cameras, margin)
    seg_path = Path(body.meta["dataset"]) / "segment.json"
    if not seg_path.exists():
        raise InputError(f"{run} tracked {body.meta['dataset']}, which segment did not write: its footage "
                         "frames are unknown")
    seg = json.loads(seg_path.read_text())
    if seg["videos"] != settings["videos"] or seg["offsets"] != settings["offsets"]:
        raise InputError(f"{run} tracked a segmentation of other inputs or offsets ({seg_path})")
    body.first += int(seg["start"])              # the tracked folder's frame 0 is this footage frame
    return body


def segment(videos: list, calibration: str | Path, out: str | Path, opts: SegmentOptions = SegmentOptions(),
            background: list | None = None, progress: bool = True) -> dict:
    """Write the mask folder ``out``; returns a summary (folder, frames, camera names, sizes)."""
    from tqdm import tqdm
    if opts.method not in METHODS:
        raise InputError(f"unknown background model {opts.method!r}; choose one of {METHODS}")
    if opts.method != "codebook" and (opts.exclude_track or opts.eps != 15.0 or tuple(opts.brightness) != (0.6, 1.25)):
        raise InputError("--exclude-track, --eps and --brightness are settings of the codebook model")
    if opts.open_px < 0 or opts.close_px < 0 or opts.min_area < 0:
        raise InputError(f"clean-up sizes must be >= 0 px, got open {opts.open_px}, close {opts.close_px}, "
                         f"min area {opts.min_area}")
    if opts.exclude_track and background is not None:
        raise InputError("--exclude-track applies to learning from the footage itself, not from --background")
    out = Path(out)
    cams = load_cameras(calibration)
    if len(cams) != len(videos):
        raise InputError(f"{calibration} has {len(cams)} cameras but {len(videos)} inputs were given")
    sources = open_sources(videos, opts.offsets, opts.scale)
    cams = fit_sizes(cams, sources, opts.cropped)
    if background is not None:
        if len(background) != len(videos):
            raise InputError(f"{len(videos)} camera inputs but {len(background)} background inputs")
        fit_sizes(cams, open_sources(background, None, opts.scale), False, "background frames")
    n = min(s.frames for s in sources)
    stop = n if opts.stop is None else min(opts.stop, n)
    if not 0 <= opts.start < stop:
        raise InputError(f"frame range {opts.start}..{stop - 1} is empty (the inputs share {n} frames)")
    settings = {"videos": [str(Path(v).resolve()) for v in videos], "calibration": str(Path(calibration).resolve()),
                "background": None if background is None else [str(Path(b).resolve()) for b in background],
                **asdict(opts)}
    settings["offsets"] = list(opts.offsets) if opts.offsets else None
    settings["brightness"] = list(opts.brightness)
    if opts.exclude_track:       # the track's poses too: masks cached from another version are stale
        settings["exclude_track"] = str(Path(opts.exclude_track).resolve())
        poses = Path(opts.exclude_track) / "poses.npz"
        settings["exclude_track_sha1"] = hashlib.sha1(poses.read_bytes()).hexdigest() if poses.exists() else None
    meta = out / "segment.json"
    defaults = json.loads(json.dumps(asdict(SegmentOptions())))          # settings added since: their defaults
    if meta.exists() and {**defaults, **json.loads(meta.read_text())} != settings:
        raise InputError(f"{out} holds masks made with other settings; choose another folder or delete it")
    out.mkdir(parents=True, exist_ok=True)
    meta.write_text(json.dumps(settings, indent=2) + "\n")
    scaled = [c.scaled(opts.scale) if opts.scale != 1.0 else c for c in cams]
    pinhole = [replace(c, dist=np.zeros(5)) for c in scaled]
    write_toml_calibration(out / "cameras.toml", pinhole)
    body = tracked_body(opts.exclude_track, settings, pinhole, opts.exclude_margin) if opts.exclude_track else None
    kw = {} if opts.method != "codebook" else {"eps_detect": opts.eps, "eps_train": opts.eps * 2 / 3,
                                                "alpha": opts.brightness[0], "beta": opts.brightness[1]}
    for i, (cam, src) in enumerate(zip(scaled, sources)):
        folder, frames = out / "masks" / cam.name, out / "images" / cam.name
        todo = [t for t in range(opts.start, stop) if not ((folder / frame_name(t - opts.start)).exists()
                                                           and (frames / frame_name(t - opts.start)).exists())]
        if not todo:
            continue
        learn_src = src if background is None else open_sources([background[i]], None, opts.scale)[0]
        undistort = undistorter(cam)
        model = make_background(opts.method, shadows=opts.shadows, **kw)
        for t, f in enumerate(tqdm(learn_src.read(0, opts.learn_frames), desc=f"background {cam.name}",
                                   unit="frame", disable=not progress)):
            covered = None if body is None else body.mask(t, i)
            model.partial_fit(undistort(f), *(() if covered is None else (covered,)))
        model.finish()
        bar = tqdm(range(todo[0], stop), desc=f"segment {cam.name}", unit="frame", disable=not progress)
        for t, img in zip(bar, src.read(todo[0], stop)):
            name, frame = folder / frame_name(t - opts.start), frames / frame_name(t - opts.start)
            if name.exists() and frame.exists():
                continue
            img = undistort(img)
            _write_atomic(name, clean_mask(model.apply(img), opts.open_px, opts.close_px, opts.min_area) * 255)
            _write_atomic(frame, img)
    return {"out": str(out), "frames": stop - opts.start, "cameras": [c.name for c in scaled],
            "size": [list(c.size) for c in scaled]}


def _write_atomic(path: Path, image: np.ndarray) -> None:
    """A PNG (uint8 mask or BGR frame) written whole or not at all (a crash must not leave a
    truncated cached file)."""
    ok, png = cv2.imencode(".png", image.astype(np.uint8))
    if not ok:
        raise OSError(f"could not encode {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".part")
    tmp.write_bytes(png.tobytes())
    tmp.replace(path)


def undistorter(cam):
    """Frame -> the same frame without lens distortion (identity for a pinhole camera)."""
    if not np.any(cam.dist):
        return lambda img: img
    m1, m2 = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, tuple(cam.size), cv2.CV_16SC2)
    return lambda img: cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
