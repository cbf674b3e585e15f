"""Synthetic multi-camera scenes from motion (thesis 4.6.1): perfect (or deliberately imperfect)
foreground masks of a body instance seen by a virtual rig, stored with their ground truth.

Realism controls, all off by default: segmentation noise (:class:`SegmentationNoise`), a
tracking body whose inner lengths or outer scale differ from the rendering body, static
occluders (blocking layers) and dynamic non-human foreground objects (:mod:`.objects`).
"""
from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.outer import OuterShape
from ..cameras.camera import Camera, CameraRig
from ..cameras.rigs import ceiling_rig, circle_rig
from ..errors import InputError
from ..io.kitchen import write_kitchen_labels, write_kitchen_poses
from ..io.scene import (frame_name, read_mask, write_ground_truth, write_image, write_mask,
                        write_scene_header, write_scene_meta)
from ..render.silhouette import SilhouetteRenderer
from ..render.zbuffer import ray_ellipsoid_depth
from ..render.conics import posed_ellipsoids
from .motion import Motion
from .noise import SegmentationNoise
from .colour import DOOR_RGB, TABLE_RGB, colour_frame, ellipsoid_colours, has_hair, room_image, surfaces
from .objects import Box, MovingBox, SwingingDoor, project_polygon

RIGS = ("circle", "ceiling")


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is rendered.

    rig: ``"circle"`` (ground-level cameras around the subject) or ``"ceiling"`` (room corners).
    cameras: 1-6 for ``circle``, 1-4 for ``ceiling``; size: image (width, height).
    radius: ``circle`` only, the cameras' distance (m, horizontal) from the rig's target
        (:func:`fitting_radius` finds one that keeps a motion in view).
    noise: segmentation noise of the foreground masks.
    length_error_pct: every inner length of the *tracking* body is the rendering body's times
        ``1 +- pct/100`` (sign drawn per length); scale_error_pct: the tracking body's outer
        scale is ``1 + pct/100``.  Both only change what the scene tells the tracker to use.
    occluders: static boxes; they hide the body where nearer to a camera, and their image
        regions are the blocking layer I_B.  dynamic_objects: moving boxes or swinging doors
        added to I_F.  mark_doors: a swinging door's closed position joins I_B too, as a user
        marks a cupboard (thesis 5.2.2: regions that are candidates for occlusions): a door
        that stands where the background plate has it hides the body without changing the
        image, so I_F alone cannot tell.  colour: also write colour camera images (:mod:`.colour`).
    seed: seeds every random choice (noise per frame is seeded by (seed, frame)).
    """

    rig: str = "circle"
    cameras: int = 3
    size: tuple[int, int] = (384, 288)
    radius: float = 4.0
    noise: SegmentationNoise = field(default_factory=SegmentationNoise)
    length_error_pct: float = 0.0
    scale_error_pct: float = 0.0
    occluders: tuple[Box, ...] = ()
    dynamic_objects: tuple[MovingBox | SwingingDoor, ...] = ()
    mark_doors: bool = True
    colour: bool = False
    seed: int = 0

    def __post_init__(self):
        if self.rig not in RIGS:
            raise InputError(f"unknown rig {self.rig!r}; choose one of {RIGS}")
        if self.rig == "circle" and not 1 <= self.cameras <= 6:
            raise InputError(f"a circle rig has 1 to 6 cameras, got {self.cameras}")
        w, h = self.size
        if w < 8 or h < 8:
            raise InputError(f"image size must be at least 8x8, got {w}x{h}")
        if not self.radius > 0:
            raise InputError(f"the circle rig's radius must be a positive distance in m, got {self.radius}")

    def make_cameras(self) -> list[Camera]:
        if self.rig == "circle":
            return circle_rig(self.cameras, radius=self.radius, size=tuple(self.size))
        return ceiling_rig(self.cameras, size=tuple(self.size))

    def to_json(self) -> dict:
        """The options as plain JSON data (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @staticmethod
    def upgraded(old: dict | None) -> dict | None:
        """Options JSON of a scene written by an older version with the options added since at
        their defaults, which are what those versions did (``radius``: 4 m), to compare with
        :meth:`to_json` (as ``segment`` compares its settings)."""
        return None if old is None else {**SceneOptions().to_json(), **old}


def tracking_body(lengths: torch.Tensor, options: SceneOptions) -> tuple[torch.Tensor, float]:
    """Inner lengths and outer scale the tracker should assume (see :class:`SceneOptions`)."""
    rng = np.random.default_rng([options.seed, 1])
    signs = torch.as_tensor(rng.choice([-1.0, 1.0], size=lengths.shape[0]))
    return lengths * (1 + options.length_error_pct / 100 * signs), 1.0 + options.scale_error_pct / 100


def foot_shadow_polygons(joints: np.ndarray, names: list[str], light=(0.6, 0.3)) -> list[np.ndarray]:
    """Floor polygons ``(24, 3)`` of shadow-like regions next to each foot near the floor:
    ellipses (0.28 x 0.12 m) on z = 0 displaced along the horizontal ``light`` direction."""
    d = np.array([light[0], light[1], 0.0])
    d /= np.linalg.norm(d)
    perp = np.array([-d[1], d[0], 0.0])
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    out = []
    for s in ("L", "R"):
        ankle, ball = joints[names.index(f"FU{s}")], joints[names.index(f"FB{s}")]
        if min(ankle[2], ball[2]) > 0.2:
            continue
        c = (ankle + ball) / 2 + 0.16 * d
        c[2] = 0.0
        out.append(c + 0.28 * np.cos(a)[:, None] * d + 0.12 * np.sin(a)[:, None] * perp)
    return out


def _fill_polygon(mask: np.ndarray, cam: Camera, poly: np.ndarray) -> None:
    uv = project_polygon(cam, poly)
    if uv is not None:
        cv2.fillPoly(mask.view(np.uint8), [uv], 1, lineType=cv2.LINE_8, shift=4)


def _floor_depth(cam: Camera, px: np.ndarray) -> np.ndarray:
    """Camera depth of the floor (z = 0) seen through ``(P, 2)`` pixels (inf: not seen)."""
    dw = cam.pixel_rays(px) @ cam.R
    with np.errstate(divide="ignore"):
        s = -cam.centre[2] / dw[:, 2]
    return np.where(s > 0, s, np.inf)


def _hide_behind(layer: np.ndarray, region: np.ndarray, box: Box, cam: Camera, depth_of) -> None:
    """Clear the pixels of ``layer`` inside the box's image ``region`` where the box is nearer
    than ``depth_of((P, 2) pixels)``."""
    ys, xs = np.nonzero(layer & region)
    if len(xs):
        px = np.c_[xs, ys].astype(float)
        hidden = box.ray_depth(cam, px) < depth_of(px)
        layer[ys[hidden], xs[hidden]] = False


def write_scene(out: str | Path, motion: Motion, options: SceneOptions = SceneOptions(), *,
                resume: bool = False, video: bool = False, sheet: bool = True,
                labels: dict[str, list[str]] | None = None, others: tuple[Motion, ...] = (),
                progress: bool = True) -> Path:
    """Render ``motion`` as a scene folder (layout in :mod:`torchmocap.io.scene`).

    Frames are written as they are rendered; ``resume=True`` keeps the frames an interrupted
    run already wrote (same motion and options).  ``video`` also writes one mask video per
    camera; ``sheet`` a contact-sheet PNG.  The ground truth is also written as a TUM-kitchen
    ``poses.csv``, and ``labels`` (per stream, one label per frame) as its ``labels.csv``, so
    the folder is a sequence of the TUM-kitchen layout too.  ``others``: more people (motions
    of the same length and rate, already placed in the room), each in its own clothes in the
    colour images and with its own ground truth (``ground_truth_person<k>.npz``, k = 1, 2, ...;
    :meth:`torchmocap.io.scene.SceneData.person`).  Returns the folder.
    """
    from tqdm.auto import tqdm

    out = Path(out)
    cams = options.make_cameras()
    model = BodyModel(lengths=motion.lengths)
    ell = OuterShape(model.tables).primitives(model.lengths)
    kin = model(motion.poses)
    T = len(motion.poses)
    track_lengths, track_scale = tracking_body(model.lengths, options)
    for o in others:
        if len(o.poses) != T or o.fps != motion.fps:
            raise InputError(f"every person needs {T} frames at {motion.fps} fps; {o.source} has "
                             f"{len(o.poses)} at {o.fps}")
    meta = {"fps": motion.fps, "frames": T, "source": motion.source,
            "camera_names": [c.name for c in cams], "options": options.to_json(), "complete": False,
            "people": 1 + len(others), "other_sources": [o.source for o in others]}
    if resume and (out / "scene.json").exists():
        old = json.loads((out / "scene.json").read_text())
        if (SceneOptions.upgraded(old.get("options")) != meta["options"] or old.get("frames") != T or old.get("source") != motion.source
                or old.get("other_sources", []) != meta["other_sources"]):
            raise InputError(f"{out}: --resume needs the same motion and options as the interrupted run")
    elif out.exists() and any(out.iterdir()):
        if not (out / "scene.json").exists():
            raise InputError(f"{out} exists and is not a scene folder; choose a new folder")
    write_scene_header(out, cams, meta)
    write_ground_truth(out, poses=motion.poses, joints=kin.joints, times=np.arange(T) / motion.fps,
                       render_lengths=model.lengths, render_scale=1.0,
                       tracking_lengths=track_lengths, tracking_scale=track_scale)
    write_kitchen_poses(out / "poses.csv", model.tables.part_names, kin.translations.numpy(), motion.fps)
    bodies = [(model, ell, kin)]
    for k, o in enumerate(others, start=1):
        m_k = BodyModel(lengths=o.lengths)
        bodies.append((m_k, OuterShape(m_k.tables).primitives(m_k.lengths), m_k(o.poses)))
        lengths_k, scale_k = tracking_body(m_k.lengths, dataclasses.replace(options, seed=options.seed + k))
        write_ground_truth(out, k, poses=o.poses, joints=bodies[-1][2].joints, times=np.arange(T) / motion.fps,
                           render_lengths=m_k.lengths, render_scale=1.0, tracking_lengths=lengths_k,
                           tracking_scale=scale_k)
    if labels is not None:
        for stream, lab in labels.items():
            if len(lab) != T:
                raise InputError(f"label stream {stream!r} has {len(lab)} labels for {T} frames")
        write_kitchen_labels(out / "labels.csv", np.arange(T), {k: list(v) for k, v in labels.items()})
    renderers = [SilhouetteRenderer(cams, b[1]) for b in bodies]
    box_regions = [[box.region(c) for c in cams] for box in options.occluders]   # static
    marked = box_regions + [[o.at(0.0).region(c) for c in cams] for o in options.dynamic_objects
                            if options.mark_doors and isinstance(o, SwingingDoor)]
    if marked:
        for ci, c in enumerate(cams):
            write_mask(out / "blocking" / f"{c.name}.png", ~np.any([r[ci] for r in marked], axis=0))
    elif (out / "blocking").exists():      # left by an earlier scene in this folder
        shutil.rmtree(out / "blocking")
    names = list(model.joint_names)
    joints = kin.joints.numpy()
    written = [out / "masks"] + ([out / "images"] if options.colour else [])
    todo = [t for t in range(T) if not (resume and all(
        (d / c.name / frame_name(t)).exists() for c in cams for d in written))]
    if options.colour:
        rooms = [room_image(c) for c in cams]
        colours = np.concatenate([ellipsoid_colours(m.tables.part_names, e.parts.numpy(), k)
                                  for k, (m, e, _) in enumerate(bodies)])
        hair = np.concatenate([has_hair(m.tables.part_names, e.parts.numpy()) for m, e, _ in bodies])
    n_static = len(options.occluders)
    plates = [surfaces(c, None, None, None, list(options.occluders) + [o.at(0.0) for o in options.dynamic_objects])[0]
              for c in cams]   # the background plate: the dynamic objects as they stand at frame 0
    chunk = 16
    bar = tqdm(total=len(todo), desc="rendering scene", unit="frame", disable=not progress)
    for s in range(0, len(todo), chunk):
        ts = todo[s:s + chunk]
        masks = np.any([r.render(b[2][ts]).numpy() for r, b in zip(renderers, bodies)], axis=0)
        posed = [posed_ellipsoids(b[2][ts], b[1]) for b in bodies]      # every person's ellipsoids
        centres, axes = torch.cat([c for c, _ in posed], 1), torch.cat([a for _, a in posed], 1)
        for k, t in enumerate(ts):
            rng = np.random.default_rng([options.seed, 2, t])
            for ci, cam in enumerate(cams):
                w, h = cam.size
                body = masks[k, ci, :h, :w]
                m = body.copy()
                shadow = np.zeros_like(m)
                if options.noise.shadows:
                    for poly in foot_shadow_polygons(joints[t], names):
                        _fill_polygon(shadow, cam, poly)
                    shadow &= ~m
                for box, regions in zip(options.occluders, box_regions):   # hide body and shadow
                    _hide_behind(m, regions[ci], box, cam, lambda px: ray_ellipsoid_depth(
                        centres[k].numpy(), axes[k].numpy(), cam, px)[0])
                    _hide_behind(shadow, regions[ci], box, cam, lambda px: _floor_depth(cam, px))
                dyn = np.zeros_like(m)
                if options.dynamic_objects or options.colour:
                    boxes = list(options.occluders) + [o.at(t / motion.fps) for o in options.dynamic_objects]
                    ids, depth = surfaces(cam, body, centres[k].numpy(), axes[k].numpy(), boxes)
                if options.dynamic_objects:   # a moved object hides the body, and where it moved from
                    dyn = (ids != plates[ci]) & (ids < len(boxes))   # shows the room: both differ
                    m &= ids >= len(boxes)                           # from the background plate
                    shadow &= ids == -1
                m |= shadow | dyn
                if options.noise.active:
                    m = options.noise.apply(m, rng)
                write_mask(out / "masks" / cam.name / frame_name(t), m)
                if options.dynamic_objects:
                    write_mask(out / "dynamic" / cam.name / frame_name(t), dyn)
                if options.colour:
                    img = colour_frame(cam, rooms[ci], ids, depth, centres[k].numpy(), axes[k].numpy(), colours,
                                       hair, [TABLE_RGB] * n_static + [DOOR_RGB] * (len(boxes) - n_static),
                                       np.random.default_rng([options.seed, 3, t, ci]))
                    write_image(out / "images" / cam.name / frame_name(t), img)
            bar.update(1)
    bar.close()
    if video:
        write_mask_videos(out, cams, T, motion.fps)
    if sheet:
        contact_sheet(out / "contact_sheet.png", out, cams, joints, names, T)
    write_scene_meta(out, {**meta, "complete": True, "frames_out_of_view": frames_out_of_view(cams, joints)})
    return out


def frames_out_of_view(cams: list[Camera], joints: np.ndarray) -> dict[str, int]:
    """Per camera, the number of frames in which some of the joints ``(T, J, 3)`` project
    outside its image (or lie behind it): the rig does not see the whole body there."""
    uv, depth = CameraRig(cams).project(torch.as_tensor(joints, dtype=torch.float64), return_depth=True)
    sizes = torch.tensor([c.size for c in cams], dtype=torch.float64)[None, :, None]
    out = (depth <= 0) | (uv < 0).any(-1) | (uv > sizes - 1).any(-1)
    return {c.name: int(n) for c, n in zip(cams, out.any(-1).sum(0).tolist())}


def fitting_radius(options: SceneOptions, joints: np.ndarray, radii=np.arange(4.0, 12.01, 0.5)) -> float:
    """The smallest of ``radii`` (m) at which a ``circle`` rig of ``options`` sees every joint
    of ``joints (T, J, 3)`` (all people's, stacked along J) in every camera's image in every
    frame (:func:`frames_out_of_view`); raises :class:`InputError` where none does (a path too
    long for the rig: centre it, or clip the motion)."""
    if options.rig != "circle":
        raise InputError(f"only a circle rig's radius can be fitted, not the {options.rig!r} rig's")
    for r in radii:
        cams = dataclasses.replace(options, radius=float(r)).make_cameras()
        if not any(frames_out_of_view(cams, joints).values()):
            return float(r)
    raise InputError(f"no circle rig up to {radii[-1]:g} m radius sees the whole motion in every frame; "
                     "centre its path (--centre) or clip it (--start/--duration)")


def write_mask_videos(root: Path, cams: list[Camera], frames: int, fps: float) -> list[Path]:
    """One grey-scale mask video per camera (``preview/<cam>.mp4``, MJPG ``.avi`` fallback)."""
    paths = []
    (root / "preview").mkdir(exist_ok=True)
    for cam in cams:
        w, h = cam.size
        for suffix, codec in ((".mp4", "mp4v"), (".avi", "MJPG")):
            path = root / "preview" / f"{cam.name}{suffix}"
            vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps, (w, h), isColor=False)
            if vw.isOpened():
                break
        else:
            raise OSError(f"OpenCV cannot write a video to {root / 'preview'}")
        for t in range(frames):
            vw.write(read_mask(root / "masks" / cam.name / frame_name(t)).astype(np.uint8) * 255)
        vw.release()
        paths.append(path)
    return paths


def contact_sheet(path: Path, root: Path, cams: list[Camera], joints: np.ndarray,
                  joint_names: list[str], frames: int, rows: int = 5) -> Path:
    """A grid of frames x cameras: foreground masks (white), blocked regions (red tint) and the
    ground-truth joints ``(T, J, 3)`` named ``joint_names`` projected (orange dots)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = np.unique(np.linspace(0, frames - 1, min(rows, frames)).round().astype(int))
    rig = CameraRig(cams)
    keep = [i for i, n in enumerate(joint_names) if n != "SEH'"]  # SEH' is not anatomical
    uv = rig.project(torch.as_tensor(joints[shown][:, keep])).numpy()
    blocking = None
    if (root / "blocking").exists():
        blocking = [read_mask(root / "blocking" / f"{c.name}.png") for c in cams]
    fig, axes = plt.subplots(len(shown), len(cams), figsize=(2.6 * len(cams), 2.1 * len(shown)),
                             squeeze=False)
    for r, t in enumerate(shown):
        for c, cam in enumerate(cams):
            m = read_mask(root / "masks" / cam.name / frame_name(int(t)))
            img = np.repeat(m[..., None].astype(float), 3, -1) * 0.9
            if blocking is not None:
                img[~blocking[c]] = img[~blocking[c]] * 0.5 + np.array([0.45, 0.0, 0.0])
            ax = axes[r, c]
            ax.imshow(img, interpolation="nearest")
            ax.scatter(uv[r, c, :, 0], uv[r, c, :, 1], s=2, c="tab:orange")
            ax.set_xlim(0, cam.size[0] - 1)
            ax.set_ylim(cam.size[1] - 1, 0)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cam.name, fontsize=8)
            if c == 0:
                ax.set_ylabel(f"frame {t}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def builtin_scene_motion(frames: int = 75, fps: float = 25.0) -> Motion:
    """The built-in motion (no data files) as a :class:`Motion` of the mean body."""
    from .motion import builtin_motion
    model = BodyModel()
    return Motion(builtin_motion(model, frames, fps), model.lengths, fps, f"built-in motion, {frames} frames")

