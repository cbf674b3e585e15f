"""Python API mirroring the command line (``torchmocap <command>``): one function per command."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from .body import BodyModel, PoseSpace, available_dof_sets, load_dof_set
from .body.kinematics_fast import FastKinematics
from .body.outer import OuterShape, body_mesh
from .cameras.camera import CameraRig
from .cameras.rigs import ceiling_rig, circle_rig
from .errors import InputError
from .io.calibration import load_cameras, save_cameras
from .sim.motion import builtin_motion
from .io.poses import PoseSequence, export_bvh, export_kitchen_csv, load_pose_sequence, save_pose_sequence


def info() -> str:
    """Summary of the body model and its d.o.f. sets."""
    model = BodyModel()
    lines = [f"body model: {model.n_parts} parts, {len(model.tables.endpoint_names)} endpoints, "
             f"full pose vector {model.full_dim} values"]
    for name in available_dof_sets():
        d = load_dof_set(model.tables, name)
        lines.append(f"  d.o.f. set {name:18s} {d.dim:3d} parameters"
                     + (" (spine coupled)" if d.spine_coupled else ""))
    ell = OuterShape(model.tables).primitives(model.lengths)
    lines.append(f"outer shape: {len(ell.names)} ellipsoids")
    return "\n".join(lines)


def demo(out: str | Path = "demo_output", frames: int = 75, fps: float = 25.0,
         n_cameras: int = 3, progress: bool = True) -> dict:
    """Pose the mean body through the built-in motion; write a pose file, BVH, TUM-kitchen CSV,
    a GLB mesh of the middle frame and a contact sheet of the body seen by a virtual rig; render
    the motion as a synthetic scene and track it with the default preset of ``track`` (a BIHS
    variant; overlay video, BVH, error plot).  Returns figures (FK throughput, stature), the
    preset's name and the written paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = BodyModel()
    poses = builtin_motion(model, frames, fps)
    seq = PoseSequence(poses, model.lengths, fps)
    paths = {"poses": out / "demo_poses.npz", "bvh": out / "demo.bvh", "csv": out / "poses.csv",
             "mesh": out / "demo_body.glb", "sheet": out / "demo_views.png"}
    save_pose_sequence(paths["poses"], seq)
    export_bvh(paths["bvh"], model, poses, fps)
    export_kitchen_csv(paths["csv"], model, poses, fps)
    kin = model(poses)
    ell = OuterShape(model.tables).primitives(model.lengths)
    body_mesh(kin, ell, index=frames // 2).export(paths["mesh"])
    cams = circle_rig(n_cameras)
    rig = CameraRig(cams)
    shown = np.linspace(0, frames - 1, 5).round().astype(int)
    fig, axes = plt.subplots(len(shown), len(cams), figsize=(2.6 * len(cams), 2.0 * len(shown)))
    axes = np.atleast_2d(axes)
    for r, f in enumerate(shown):
        mesh = body_mesh(kin, ell, index=int(f), subdivisions=1)
        uv = rig.project(torch.as_tensor(mesh.vertices)[None])[0].numpy()
        for c in range(len(cams)):
            ax = axes[r, c]
            ax.triplot(uv[c, :, 0], uv[c, :, 1], mesh.faces, lw=0.15, color="tab:blue")
            w, h = cams[c].size
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cams[c].name, fontsize=8)
            if c == 0:
                ax.set_ylabel(f"frame {f}", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["sheet"], dpi=90)
    plt.close(fig)
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    fk = FastKinematics(model, space)
    x = space.from_full(poses).float().repeat(10000 // frames + 1, 1)[:10000]
    res = fk(x)
    t0 = time.perf_counter()
    fk(x, res)
    rate = len(x) / (time.perf_counter() - t0)
    verts = body_mesh(kin, ell, index=0).vertices
    scene = _demo_scene(out / "scene", poses, model, fps, n_cameras, progress)
    paths["scene"] = out / "scene"
    tracked = track_dataset(out / "scene", out / "track", overlay=True, progress=progress)
    paths["tracked poses"] = out / "track" / "poses.npz"
    paths["tracked BVH"] = out / "track" / "poses.bvh"
    paths["overlay video"] = out / "track" / "overlay.mp4"
    paths["error plot"] = out / "track" / "errors.png"
    return {"paths": paths, "fk_poses_per_s": rate, "height_m": float(np.ptp(verts[:, 2])),
            "frames": frames, "tracked": tracked, "preset": tracked.preset, **scene}


def _demo_scene(root: Path, poses: torch.Tensor, model: BodyModel, fps: float, n_cameras: int,
                progress: bool) -> dict:
    """Render the built-in motion as a synthetic scene, check that its ground truth scores zero
    shape error, and time the scoring path for 10^4 particles around one frame."""
    from .io.scene import read_scene
    from .render.silhouette import SilhouetteRenderer
    from .sim.motion import Motion
    from .sim.scene import SceneOptions, write_scene
    motion = Motion(poses, model.lengths, fps, f"built-in motion, {len(poses)} frames").restricted("tracking")
    scene = read_scene(write_scene(root, motion, SceneOptions(cameras=n_cameras), progress=progress))
    ell = OuterShape(model.tables).primitives(model.lengths)
    renderer = SilhouetteRenderer(scene.cameras, ell)
    kin = model(scene.poses)
    gt_error = sum(int(renderer.score(kin[t], renderer.observe(scene.foreground(t))).total[0])
                   for t in range(len(scene)))
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    t_mid = len(scene) // 2
    template = scene.poses[t_mid]
    fk = FastKinematics(model, space, template)
    g = torch.Generator().manual_seed(0)
    x = space.from_full(template[None]) + 0.05 * torch.randn(10_000, space.dim, generator=g, dtype=torch.float64)
    obs = renderer.observe(scene.foreground(t_mid))
    times = []
    for _ in range(6):      # first call warms up; median of the other five
        t0 = time.perf_counter()
        scores = renderer.score_poses(x, fk, obs)
        times.append(time.perf_counter() - t0)
    rate = len(x) / float(np.median(times[1:]))
    return {"scene_frames": len(scene), "scene_gt_error": gt_error, "score_evals_per_s": rate,
            "particle_error_median": float(scores.total.double().median())}


def retarget_file(source: str | Path, out: str | Path, *, asf: str | Path | None = None,
                  correspondence: str | None = None, stride: int = 1, bvh_unit: float = 0.01,
                  bvh: str | Path | None = None, csv: str | Path | None = None,
                  report: str | Path | None = None, progress: bool = True, **fit_options):
    """Retarget an AMC (+ASF) or BVH file to our body; write the pose file (and optionally a
    BVH, a TUM-kitchen CSV and the residual report).  Returns the :class:`RetargetResult`."""
    from .retarget.fit import load_correspondence, retarget
    from .retarget.sources import load_source
    src = load_source(source, asf=asf, bvh_unit=bvh_unit, stride=stride)
    corr = load_correspondence(correspondence or src.correspondence)
    res = retarget(src.positions, src.names, corr, progress=progress, **fit_options)
    save_pose_sequence(out, PoseSequence(res.poses, res.lengths, src.fps))
    model = BodyModel(lengths=res.lengths)
    if bvh:
        export_bvh(bvh, model, res.poses, src.fps)
    if csv:
        export_kitchen_csv(csv, model, res.poses, src.fps)
    if report:
        Path(report).write_text(res.report() + "\n")
    return res


def convert_poses(source: str | Path, out: str | Path) -> None:
    """Convert a native pose file to BVH (``.bvh``) or TUM-kitchen CSV (``.csv``)."""
    seq = load_pose_sequence(source)
    model = seq.model()
    suffix = Path(out).suffix.lower()
    if suffix == ".bvh":
        export_bvh(out, model, seq.poses, seq.fps)
    elif suffix == ".csv":
        export_kitchen_csv(out, model, seq.poses, seq.fps)
    else:
        raise InputError(f"{out}: choose a .bvh or .csv output")


def convert_calibration(source: str | Path, out: str | Path, fmt: str | None = None) -> int:
    """Read any supported calibration file and write it in another format; returns the count."""
    cams = load_cameras(source)
    save_cameras(out, cams, fmt)
    return len(cams)


def make_rig(out: str | Path, kind: str = "circle", n: int = 3, width: int = 384,
             height: int = 288, fmt: str | None = None) -> int:
    """Write a virtual rig (``circle``: ground level around the subject; ``ceiling``: room
    corners) as a calibration file."""
    if kind == "circle":
        cams = circle_rig(n, size=(width, height))
    elif kind == "ceiling":
        cams = ceiling_rig(n, size=(width, height))
    else:
        raise InputError(f"unknown rig kind {kind!r} (circle or ceiling)")
    save_cameras(out, cams, fmt)
    return len(cams)


def export_mesh(poses: str | Path, out: str | Path, frame: int = 0, scale: float = 1.0) -> None:
    """Write the posed body of one frame of a pose file as OBJ/PLY/GLB (by extension)."""
    seq = load_pose_sequence(poses)
    if not 0 <= frame < len(seq.poses):
        raise InputError(f"frame {frame} outside 0..{len(seq.poses) - 1} of {poses}")
    model = seq.model()
    kin = model(seq.poses[frame:frame + 1])
    body_mesh(kin, OuterShape(model.tables).primitives(model.lengths, scale)).export(out)


def view_poses(poses: str | Path, out: str | Path | None = None, *, png_dir: str | Path | None = None,
               frames: str | None = None, size: str = "480x480", distance: float = 4.0, azimuth: float = 30.0,
               orbit: float = 0.0, scale: float = 1.0, progress: bool = True) -> int:
    """3-D view of a pose file (see ``torchmocap view --help``); returns the frames drawn."""
    from .render.view3d import render_view
    if out is None and png_dir is None:
        raise InputError("give a video to write (--out) and/or a PNG folder (--png)")
    seq = load_pose_sequence(poses)
    start, stop = parse_frames(frames)
    stop = len(seq.poses) if stop is None else min(stop, len(seq.poses))
    if start >= stop:
        raise InputError(f"frame range {frames!r} is empty for the {len(seq.poses)} frames of {poses}")
    return render_view(seq.model(), seq.poses[start:stop], seq.fps, out, png_dir, parse_size(size), distance,
                       azimuth, orbit, scale, start, progress)


def parse_size(text: str) -> tuple[int, int]:
    """``"384x288"`` -> (384, 288)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"image size must look like 384x288, got {text!r}") from None
    return w, h


def make_scene(out: str | Path, *, source: str | Path | None = None, asf: str | Path | None = None,
               start: float = 0.0, duration: float | None = None, frames: int = 75,
               fps: float = 25.0, rig: str = "circle", cameras: int = 3, size: str = "384x288",
               radius: float | str = 4.0, jitter: float = 0.0, holes: float = 0.0, blobs: float = 0.0, shadows: bool = False,
               length_error: float = 0.0, scale_error: float = 0.0, occluder: bool = False,
               dynamic_objects: int = 0, door: bool = False, colour: bool = False, kitchen: bool = False,
               labels: str | Path | None = None, label_fps: float = 120.0,
               second: str | Path | None = None, second_offset: tuple[float, float] = (-0.9, -0.5), seed: int = 0,
               dof_set: str = "full", video: bool = False, centre: bool = False,
               sheet: bool = True, resume: bool = False, progress: bool = True) -> tuple[Path, int]:
    """Render a synthetic scene folder (see ``torchmocap scene --help``); returns (folder, frames).

    ``kitchen``: the synthetic kitchen (4 ceiling-corner cameras, the counter, the door, colour
    images); ``labels``: a label file of the source (see :func:`read_track_labels`) written as
    the scene's TUM-kitchen ``labels.csv``; ``centre``: move the source's motion so that its
    path is centred in the rig (:meth:`~.sim.motion.Motion.centred`; a second person keeps its
    offset from the first).  ``radius``: the circle rig's camera distance (m), or ``"fit"``: the
    smallest of 4, 4.5, ... 12 m at which every joint of every person stays in every camera's
    image (:func:`~.sim.scene.fitting_radius`).  The scene's ``scene.json`` counts, per camera,
    the frames in which the body leaves the image (``frames_out_of_view``)."""
    from .sim.motion import mocap_motion
    from .sim.noise import SegmentationNoise
    from .sim.objects import default_door, default_dynamic_objects, default_occluder, kitchen_counter
    from .sim.scene import SceneOptions, builtin_scene_motion, fitting_radius, write_scene
    fit = radius == "fit"
    if not fit and not isinstance(radius, (int, float)):
        raise InputError(f"the rig's radius must be a distance in m or 'fit', got {radius!r}")
    if kitchen:
        rig, cameras, occluder, door, colour = "ceiling", 4, True, True, True
    options = SceneOptions(rig=rig, cameras=cameras, size=parse_size(size), radius=4.0 if fit else float(radius),
                           noise=SegmentationNoise(jitter_px=jitter, holes=holes, blobs=blobs, shadows=shadows),
                           length_error_pct=length_error, scale_error_pct=scale_error,
                           occluders=((kitchen_counter() if kitchen else default_occluder()),) if occluder else (),
                           dynamic_objects=tuple(default_dynamic_objects(dynamic_objects, seed))
                           + ((default_door(),) if door else ()), colour=colour, seed=seed)
    if source is None:
        motion = builtin_scene_motion(frames, fps)
    else:
        motion = mocap_motion(source, fps, asf=asf, start=start, duration=duration, progress=progress)
    if dof_set != "full":
        motion = motion.restricted(dof_set)
    shift = torch.zeros(2, dtype=motion.poses.dtype)
    if centre:
        moved = motion.centred()
        shift = moved.poses[0, :2] - motion.poses[0, :2]
        motion = moved
    streams = None if labels is None else read_track_labels(labels, len(motion.poses), motion.fps,
                                                             label_fps=label_fps, start=motion.start)
    others = ()
    if second is not None:
        from .sim.motion import Motion
        b = mocap_motion(second, fps, start=start, duration=len(motion.poses) / fps, progress=progress)
        if dof_set != "full":
            b = b.restricted(dof_set)
        poses = b.poses[:len(motion.poses)].clone()
        poses[:, :2] += torch.tensor(second_offset, dtype=poses.dtype) + shift.to(poses.dtype)
        others = (Motion(poses, b.lengths, b.fps, f"{b.source} moved by {tuple(second_offset)} m"),)
    if fit:
        joints = np.concatenate([BodyModel(lengths=m.lengths)(m.poses).joints.detach().numpy()
                                 for m in (motion, *others)], axis=1)
        options = dataclasses.replace(options, radius=fitting_radius(options, joints))
    path = write_scene(out, motion, options, resume=resume, video=video, sheet=sheet, labels=streams,
                       others=others, progress=progress)
    return path, len(motion.poses)


def parse_frames(text: str | None) -> tuple[int, int | None]:
    """``"START:STOP"`` (either may be empty) -> (start, stop or None)."""
    if not text:
        return 0, None
    try:
        a, _, b = text.partition(":")
        start = int(a) if a else 0
        stop = int(b) if b else None
    except ValueError:
        raise InputError(f"frame range must look like START:STOP, got {text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise InputError(f"frame range {text!r} is empty or negative")
    return start, stop


def calibrate_cameras(videos: list, board: str | Path, out: str | Path, *, intrinsics: str | Path | None = None,
                      reference: int = 0, names: list[str] | None = None, step: int = 1, fmt: str | None = None,
                      progress: bool = True):
    """Calibrate cameras from synchronised ChArUco videos (see ``torchmocap calibrate --help``);
    writes the calibration to ``out`` and ``<out>.report.json``; returns the
    :class:`~.calibrate.solve.CalibrationReport`."""
    import json

    from .calibrate.board import BoardSpec
    from .calibrate.solve import calibrate
    from .io.calibration import load_cameras, save_cameras
    given = load_cameras(intrinsics) if intrinsics else None
    cams, report = calibrate(list(videos), BoardSpec.from_toml(board), intrinsics=given, reference=reference,
                             names=names, step=step, progress=progress)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_cameras(out, cams, fmt)
    out.with_name(out.name + ".report.json").write_text(json.dumps(report.as_dict(), indent=2) + "\n")
    return report


def segment_footage(videos: list, calibration: str | Path, out: str | Path, *, method: str = "codebook",
                    background: list | None = None, learn_frames: int = 50, frames: str | None = None,
                    offsets: list[int] | None = None, scale: float = 1.0, shadows: bool = True,
                    open_px: int = 3, close_px: int = 7, min_area: int = 50, cropped: bool = False, eps: float = 15.0,
                    brightness: tuple[float, float] = (0.6, 1.25), exclude_track: str | Path | None = None,
                    exclude_margin: int = 10, progress: bool = True) -> dict:
    """Foreground masks of synchronised camera footage (see ``torchmocap segment --help``)."""
    from .segment.run import SegmentOptions, segment
    start, stop = parse_frames(frames)
    opts = SegmentOptions(method=method, start=start, stop=stop, scale=scale,
                          offsets=tuple(offsets) if offsets else None, learn_frames=learn_frames,
                          shadows=shadows, open_px=open_px, close_px=close_px, min_area=min_area,
                          cropped=cropped, eps=eps,
                          brightness=tuple(brightness),
                          exclude_track=None if exclude_track is None else str(exclude_track),
                          exclude_margin=exclude_margin)
    return segment(list(videos), calibration, out, opts, background=background, progress=progress)


def track_dataset(dataset: str | Path, out: str | Path, *, frames: str | None = None, resume: bool = False,
                  progress: bool = True, **options):
    """Track a dataset (see ``torchmocap track --help``); returns a :class:`~.track.run.TrackSummary`."""
    from .track.run import TrackOptions, track
    start, stop = parse_frames(frames)
    return track(dataset, out, TrackOptions(start=start, stop=stop, **options), resume=resume, progress=progress)


def track_people(dataset: str | Path, out: str | Path, people, *, frames: str | None = None, resume: bool = False,
                 progress: bool = True, **options) -> dict:
    """Track several people of a synthetic scene together (``torchmocap track --people``), each
    on the foreground without the others at their latest estimates; one result folder per
    person, ``out/person<P>``.  Returns ``{person: TrackSummary}``."""
    from .track.run import TrackOptions, track_people as run_people
    start, stop = parse_frames(frames)
    return run_people(dataset, out, TrackOptions(start=start, stop=stop, people=tuple(people), **options),
                      resume=resume, progress=progress)


def read_track_labels(path: str | Path, n: int, fps: float, *, label_fps: float = 120.0,
                      start: float = 0.0) -> dict:
    """Per-frame labels ``{stream: (n,) str}`` for a track of n frames at ``fps``: a TUM-kitchen
    ``labels.csv`` (``instance,<stream>...``, one row per pose) or a ``frame,label`` file of the
    source recording at ``label_fps`` (the mocap6 CMU labels; the track starting ``start`` s
    into it)."""
    from .errors import FormatError
    from .io.kitchen import read_kitchen_labels
    from .io.labels import labels_at_rate, read_frame_labels
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"label file {path} not found")
    head = path.read_text().split("\n", 1)[0].strip().split(",")
    if head[0] == "instance":
        _, streams = read_kitchen_labels(path)
        for s, lab in streams.items():
            if len(lab) != n:
                raise FormatError(path, f"{len(lab)} label rows for {n} pose frames")
        return {s: np.array(v, dtype=str) for s, v in streams.items()}
    frames, lab = read_frame_labels(path)
    return {"label": labels_at_rate(frames, lab, label_fps, fps, n, start=start, path=path)}


def learn_graph(poses: list, out: str | Path, *, labels: list | None = None, graph: str | Path | None = None,
                s: int = 7, min_move: float = 0.02, eps_sn: float = 0.05, eps_tn: int = 25,
                frame: str = "pelvis", label_fps: float = 120.0, label_start: float = 0.0,
                progress: bool = True):
    """Build (or, with ``graph``, extend) a spatio-temporal neighbourhood graph from pose files
    (native .npz, our BVH, TUM-kitchen CSV or sequence folders, whose labels.csv is used) with
    optional per-file labels; writes it to ``out`` and returns it.  The snippet settings apply
    to a new graph; an extended one keeps its own."""
    from tqdm import tqdm

    from .errors import InputError
    from .motion.graph import GraphSettings, MotionGraph, load_graph
    from .motion.snippets import load_joint_track
    if labels is not None and len(labels) != len(poses):
        raise InputError(f"{len(poses)} pose files but {len(labels)} label files")
    g = load_graph(graph) if graph else MotionGraph(GraphSettings(s, min_move, eps_sn, eps_tn, frame))
    for i, path in enumerate(tqdm(poses, desc="learning", unit="sequence", disable=not progress)):
        track = load_joint_track(path)
        lab_path = labels[i] if labels else (Path(path) / "labels.csv" if Path(path).is_dir() else None)
        lab = None
        if lab_path is not None and Path(lab_path).exists():
            lab = read_track_labels(lab_path, len(track), track.fps, label_fps=label_fps, start=label_start)
        if len(g) and (lab is None) != (not g.g.nodes[0]["labels"]):
            raise InputError(f"{path}: mixing labelled and unlabelled sequences in one graph")
        g.add_track(track, lab, name=str(path))
    g.save(out)
    return g


def recognize(graph: str | Path, poses: str | Path, out: str | Path, *, labels: str | Path | None = None,
              smoothing: str = "hmm", relax: float | None = None, features: str = "motion", label_fps: float = 120.0,
              label_start: float = 0.0) -> dict:
    """Label every frame of a pose file with the activities of a labelled graph; writes
    ``labels.csv`` (``instance,<stream>...``) into ``out`` and, given true ``labels``, per stream
    ``report_<stream>.md`` and ``confusion_<stream>.png``.  Returns {stream: accuracy or None}."""
    from .io.kitchen import write_kitchen_labels
    from .motion.graph import load_graph
    from .motion.snippets import load_joint_track
    from .recognize.activity import ActivityRecognizer
    from .recognize.report import classification_report, plot_confusion
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rec = ActivityRecognizer.from_graph(load_graph(graph), smoothing=smoothing, relax=relax,
                                         features=features)
    track = load_joint_track(poses)
    pred = {s: rec.predict(track, s) for s in rec.streams_}
    write_kitchen_labels(out / "labels.csv", np.arange(len(track)), {s: list(v) for s, v in pred.items()})
    acc = {s: None for s in pred}
    if labels is not None:
        truth = read_track_labels(labels, len(track), track.fps, label_fps=label_fps, start=label_start)
        for s, p in pred.items():
            if s not in truth:
                continue
            rep = classification_report(truth[s], p, rec.classes_(s))
            (out / f"report_{s}.md").write_text(rep.markdown(f"{Path(poses).name}, stream {s}") + "\n")
            plot_confusion(out / f"confusion_{s}.png", rep, f"{Path(poses).name}, stream {s}")
            acc[s] = rep.accuracy
    return acc
