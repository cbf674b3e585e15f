"""The tracking job behind ``torchmocap track``: a dataset in, a result folder out.

Result folder::

    track.json        settings (dataset, preset, seed, d.o.f. set, body, frame range) and
                      "complete"; written atomically
    frames.jsonl      one JSON line per finished frame (pose, evaluations, time, shape error,
                      flags), appended and flushed as each frame finishes
    state.npz         the particle set (and the motion predictor's state) after the last finished
                      frame (atomic), for --resume
    graph_log.jsonl   with --learn: the vertices added to the motion graph, one per line, for --resume
    poses.npz         native pose sequence (also poses_smoothed.npz with --smooth)
    poses.bvh, poses.csv   BVH and TUM-kitchen CSV (of the smoothed poses with --smooth)
    stats.csv         per frame: evaluations, seconds, shape error, foreground, flags
    errors.csv, errors.png, summary.json   joint errors against ground truth (scenes only)
    overlay.mp4       with --overlay: the projected model over the masks, cameras tiled
    motion_graph.npz  with --learn: the motion graph grown from this run's uninformed frames
    appearance.npz    with --environment: the learned appearance model (see .environment)
    backward/, backward_init.npz   with --two-pass: the backward pass and its initial pose; the
                      exports above are then the merged track's (see .two_pass)

Several people tracked together (:func:`track_people`, ``--people``) write one such folder per
person, ``OUT/person<P>/``, and ``OUT/people.json`` (the people and their folders).

With ``graph`` (a motion graph of ``torchmocap learn`` or of an earlier ``--learn`` run) every
frame is tracked in one of the modes of thesis Alg 6.1 (no motion / informed prediction /
uninformed), recorded per frame (``mode`` in frames.jsonl and stats.csv) and summarised per
mode in summary.json.

A crash or Ctrl-C keeps every finished frame; ``resume=True`` continues after the last one and
gives the same poses as an uninterrupted run (each frame's random numbers depend only on the
seed and the frame number, and the particle set is restored bit for bit).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..body.kinematics import BodyModel
from ..body.pose import PoseSpace, load_dof_set
from ..body.smoothing import smooth_poses
from ..config import DEFAULT_PRESET
from ..errors import FormatError, InputError
from ..io.masks import open_dataset
from ..io.poses import PoseSequence, export_bvh, export_kitchen_csv, load_pose_sequence, save_pose_sequence
from ..io.scene import SceneData
from .config import load_sampler
from .particles import ParticleSet
from .tracker import LOW_VARIANCE, FrameResult, Tracker, rough_initial_poses

INIT_CHOICES = ("dataset", "default")
BODY_CHOICES = ("dataset", "mean")


@dataclass(frozen=True)
class TrackOptions:
    """Settings of a tracking run (see ``torchmocap track --help``).

    init: ``"dataset"`` (ground truth of frame ``start``; scenes only), ``"default"`` (a rough
    upright pose at the triangulated subject position, refined on the first frame) or a native
    pose file (its first frame).  body: ``"dataset"`` (the scene's tracking body), ``"mean"``
    or a native pose file (its lengths).  smooth: window of the temporal smoothing (0 = off).
    ignore_blocking: track without the dataset's blocking layers (the control experiment of the
    layered environment model).  environment: filter the foreground with the appearance model
    and eqs 5.7-5.9 (needs colour images); appearance_refresh: frames between its refinements;
    colour_term: with ``environment``, the appearance weight of eqs 5.1-5.4 on the ``"head"``
    (the thesis's recommendation), the whole ``"body"``, or ``"off"``; complete_foreground:
    with ``environment``, pixels within this many px of a part of the last estimate that look
    like that part join the foreground (0: off; :class:`.environment.ForegroundCompletion`).
    proposal: a next-pose checkpoint whose predictions join the graph's as candidates of
    informed frames (:mod:`torchmocap.motion.proposal`); proposal_informs: its candidates alone
    make a frame informed (without a graph: every moving frame).  person: in a scene of several
    people, whose ground truth initialises and scores the run (the others are, to this run,
    dynamic objects);
    exclude: finished tracks of the other people, whose silhouettes are removed and blocked
    (:class:`.environment.OtherPeople`); people: the people of a joint run
    (:func:`track_people`; each person's own run records it).  score_scale, informed_scale:
    image scales at which uninformed frames and informed and still frames (and every frame of
    the low_variance control) score their particles (:class:`.tracker.Tracker`).  reverse:
    track the frame range from its last frame back to its first (``init: "dataset"`` then
    starts from the ground truth of the last frame); two_pass: track it forwards, then
    backwards from the forward estimate of the last frame, and keep where the passes disagree
    the smoothest path through both (:mod:`.two_pass`).  Neither works with a motion
    model (graph, learn, proposal), whose motions run forwards in time.
    """

    preset: str = DEFAULT_PRESET
    dof_set: str = "tracking"
    init: str = "dataset"
    body: str = "dataset"
    scale: float | None = None
    seed: int = 0
    start: int = 0
    stop: int | None = None
    estimate: str | None = None
    particles_scale: float = 1.0
    smooth: int = 0
    overlay: bool = False
    fps: float | None = None
    backend: str = "numba"
    presets_file: str | None = None
    graph: str | None = None
    learn: bool = False
    low_variance: bool = False
    match_radius: float | None = None
    match_features: str = "motion"
    score_scale: float = 1.0
    informed_scale: float = 0.5
    joint_motion: bool = True
    ignore_blocking: bool = False
    environment: bool = False
    appearance_refresh: int = 0
    colour_term: str = "head"
    complete_foreground: int = 0
    proposal: str | None = None
    proposal_informs: bool = False
    person: int = 0
    exclude: tuple[str, ...] = ()
    people: tuple[int, ...] = ()
    reverse: bool = False
    two_pass: bool = False

    def __post_init__(self):
        # file options given as Paths (library callers) are kept as the strings the CLI gives,
        # so that track.json records them and a resumed run compares equal
        for name in ("init", "body", "presets_file", "graph", "proposal"):
            if isinstance(getattr(self, name), Path):
                object.__setattr__(self, name, str(getattr(self, name)))
        object.__setattr__(self, "exclude", tuple(str(e) for e in self.exclude))

    def to_json(self) -> dict:
        return json.loads(json.dumps(self.__dict__))          # tuples as lists, as read back


@dataclass
class TrackSummary:
    out: Path
    frames: int
    resumed_from: int
    seconds_per_frame: float
    evaluations_per_frame: float
    errors: dict | None
    flagged: int
    modes: dict | None = None
    #: frames searched again for a poor fit (preset ``recover``), and of them those it improved
    retried: int = 0
    recovered: int = 0
    #: the sampler preset the frames were tracked with
    preset: str = ""
    #: a two-pass run's merge (:mod:`.two_pass`): frames taken from the backward pass, etc.
    two_pass: dict | None = None


def _atomic_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


#: options added since runs were first written, with the values that give the older behaviour
LEGACY_OPTIONS = {"match_features": "snippet", "score_scale": 1.0, "people": [], "complete_foreground": 0,
                  "reverse": False, "two_pass": False}
#: sampler settings added since they were first recorded, at the values runs before them used
LEGACY_SAMPLER_SETTINGS = {"sigma_scale": [], "proposals": None, "recover_refine": 0, "recover_spread": 0.0}
#: keys of the limb proposals added since they were first recorded, likewise
LEGACY_PROPOSAL_SETTINGS = {"probes": 0, "tolerance": 0.0, "separate": False}
#: options that only matter to runs with a motion model
MOTION_OPTIONS = ("match_features", "match_radius", "joint_motion")


def _legacy_settings(recorded: dict) -> dict:
    """Sampler settings recorded by an older version with the settings added since at the
    values that version used (``--resume`` compares them with the preset's)."""
    out = {**LEGACY_SAMPLER_SETTINGS, **recorded}
    if isinstance(out["proposals"], dict):
        out["proposals"] = {**LEGACY_PROPOSAL_SETTINGS, **out["proposals"]}
    return out


def _effective(options: dict | None) -> dict | None:
    """A run's options as far as they decide its result: options missing from runs of older
    versions take their older behaviour, and matching options are dropped from runs without a
    motion model (graph, learning or neural proposals); ``--resume`` compares these."""
    if options is None:
        return None
    out = {**LEGACY_OPTIONS, **options}
    if not (out.get("graph") or out.get("learn") or out.get("proposal")):
        out = {k: v for k, v in out.items() if k not in MOTION_OPTIONS}
    return out


def _save_state(path: Path, frame: int, tracker: Tracker) -> None:
    p = tracker.particles
    tmp = path.with_name("state.tmp.npz")
    predictor = "" if tracker.predictor is None else tracker.predictor.state()
    np.savez(tmp, frame=frame, x=p.x.numpy(), errors=p.errors.numpy(), log_w=p.log_w.numpy(),
             last=tracker.last.numpy(), predictor=np.array(predictor))
    tmp.replace(path)


def _body(opts: TrackOptions, data) -> tuple[BodyModel, float]:
    if opts.body == "dataset":
        if not isinstance(data, SceneData):
            raise InputError("--body dataset needs a synthetic scene; give --body mean or a pose file")
        lengths, scale = data.tracking_lengths, data.tracking_scale
    elif opts.body == "mean":
        lengths, scale = None, 1.0
    else:
        lengths, scale = load_pose_sequence(opts.body).lengths, 1.0
    return BodyModel(lengths=lengths), float(opts.scale if opts.scale is not None else scale)


def _initial(opts: TrackOptions, data, model: BodyModel, space: PoseSpace,
             first: int) -> tuple[torch.Tensor, torch.Tensor, int]:
    """(template (87,), hypotheses (K, D), refine steps for the first frame); ``first``: the
    frame tracked first."""
    if opts.init == "dataset":
        if not isinstance(data, SceneData):
            raise InputError("--init dataset needs a synthetic scene with ground truth; give --init "
                             "default or a pose file")
        full = data.poses[first].double()
        return full, space.clamp(space.from_full(full[None])), 1
    if opts.init == "default":
        template = torch.zeros(model.full_dim, dtype=torch.float64)
        return template, rough_initial_poses(model, space, data.cameras, data.foreground(first), template), 3
    seq = load_pose_sequence(opts.init)
    full = seq.poses[0].double()
    x = space.from_full(full[None])
    try:
        space.validate(x, f"initial pose ({opts.init}, frame 0)")
    except InputError as e:
        raise InputError(f"{e}; the tracker needs a pose inside the joint limits") from None
    return full, x, 1


def _read_lines(path: Path) -> list[str]:
    """The complete JSON lines of a log written line by line (a torn last line from a crash
    is dropped)."""
    lines = []
    if not path.exists():
        return lines
    for line in path.read_text().splitlines():
        try:
            json.loads(line)
        except json.JSONDecodeError:
            break
        lines.append(line)
    return lines


def _restore_predictor(out: Path, last: int, predictor, state: str, learn: bool) -> None:
    """The motion predictor as it was after frame ``last``: the graph's logged vertices up to
    it replayed, the saved online state; the log loses the vertices of an unfinished frame."""
    lines = _read_lines(out / "graph_log.jsonl") if learn else []
    lines = [ln for ln in lines if json.loads(ln)["at"] <= last]
    predictor.restore(state, lines, last)
    if learn:
        (out / "graph_log.jsonl").write_text("".join(ln + "\n" for ln in lines))


def _read_frames(path: Path) -> list[dict]:
    """Finished frames of frames.jsonl (a torn last line from a crash is dropped)."""
    return [json.loads(line) for line in _read_lines(path)]


class TrackRun:
    """One person's tracking run: set up by the constructor (which, with ``resume``, reads the
    frames already finished in ``out``), started by :meth:`open` (the saved state restored),
    then one frame per :meth:`step`; :meth:`finish` writes the exports of a complete run,
    :meth:`interrupted` those of the frames finished so far.

    ``others``: the removers of other people (objects with ``remove(t, foreground, blocking)``,
    :class:`.environment.OtherPeople`): those of ``opts.exclude``; a joint run adds its own.
    """

    def __init__(self, dataset: str | Path, out: str | Path, opts: TrackOptions, resume: bool):
        data = open_dataset(dataset, opts.fps)
        if opts.person:
            if not isinstance(data, SceneData):
                raise InputError("--person needs a synthetic scene (other datasets hold no ground truth per person)")
            data = data.person(opts.person)
        out = Path(out)
        model, scale = _body(opts, data)
        space = PoseSpace(model.tables, load_dof_set(model.tables, opts.dof_set))
        sampler = load_sampler(opts.preset, space, opts.presets_file)
        if opts.particles_scale != 1.0:
            sampler = sampler.scaled(opts.particles_scale)
        if opts.low_variance:          # the sampler of informed frames, on every frame (control experiment)
            sampler = sampler.scaled(*LOW_VARIANCE)
        if opts.estimate is not None:
            from dataclasses import replace
            sampler = replace(sampler, estimate=opts.estimate)
        stop = len(data) if opts.stop is None else min(opts.stop, len(data))
        if not 0 <= opts.start < stop:
            raise InputError(f"frame range {opts.start}..{stop - 1} is empty (the dataset has {len(data)} frames)")
        if opts.complete_foreground < 0:
            raise InputError(f"--complete-foreground {opts.complete_foreground}: give a margin in px (0: off)")
        if opts.complete_foreground and not opts.environment:
            raise InputError("--complete-foreground needs --environment (it finds body pixels by the "
                             "appearance model's colours)")
        if (opts.reverse or opts.two_pass) and (opts.graph or opts.learn or opts.proposal):
            raise InputError("--two-pass cannot be combined with --graph, --learn or --proposal: their motion "
                             "models predict forwards in time, and the second pass runs backwards")
        if opts.reverse and opts.two_pass:
            raise InputError("two_pass runs the backward pass itself; give it without reverse")
        #: the frame tracked first (the last of the range when tracking backwards)
        self.first = stop - 1 if opts.reverse else opts.start
        template, x0, refine = _initial(opts, data, model, space, self.first)
        predictor = None
        if opts.graph or opts.learn or opts.proposal:
            from ..motion.graph import MotionGraph, load_graph
            from ..motion.predict import MotionPredictor, PredictionSettings
            graph = load_graph(opts.graph) if opts.graph else MotionGraph()
            predictor = MotionPredictor(graph, model, data.fps, learn=opts.learn, name=str(dataset),
                                        settings=PredictionSettings(match_features=opts.match_features,
                                                                    match_radius=opts.match_radius,
                                                                    joint_motion=opts.joint_motion))
        tracker = Tracker(data.cameras, model, space, sampler, data.fps, template, scale=scale, seed=opts.seed,
                          backend=opts.backend, predictor=predictor, score_scale=opts.score_scale,
                          informed_scale=opts.informed_scale, stream=int(opts.reverse))
        if opts.low_variance:          # the control searches every frame as informed frames are searched
            tracker.scales["uninformed"] = opts.informed_scale
        if opts.proposal:
            from ..motion.proposal import NeuralProposal
            tracker.proposal = NeuralProposal(opts.proposal, model, space, template)
            tracker.proposal_informs = opts.proposal_informs
        tracker.start(x0)
        self.others = []
        if opts.exclude:
            from .environment import OtherPeople
            self.others.append(OtherPeople.from_runs(opts.exclude, data.cameras))
        self.blocking = None if opts.ignore_blocking else data.blocking()
        env = None
        if opts.environment:
            from .environment import EnvironmentFilter
            env = EnvironmentFilter(data, model, scale, opts.appearance_refresh, out / "appearance.npz")
            if opts.colour_term != "off":
                from .environment import ColourTerm
                tracker.colour = ColourTerm(env.model, tracker.renderer, tracker.fk, space, opts.colour_term)
        self.data, self.out, self.opts, self.model, self.scale = data, out, opts, model, scale
        self.tracker, self.predictor, self.env, self.template, self.refine = tracker, predictor, env, template, refine
        self.x0 = x0[0]                   # the estimate before the first frame (Tracker.start)
        self.stop = stop
        self._near = None
        self.meta = {"format": "torchmocap-track", "version": 1, "dataset": str(Path(dataset).resolve()),
                     "options": opts.to_json(), "sampler": sampler.summary(),
                     "sampler_settings": sampler.settings(), "fps": data.fps,
                     "frames": [opts.start, stop], "lengths": model.lengths.tolist(), "scale": scale,
                     "template": template.tolist(), "dof_names": list(space.names), "complete": False}
        self.frames_path, self.state_path = out / "frames.jsonl", out / "state.npz"
        self.rows: list[dict] = []
        self.resumed_from = 0
        if resume and (out / "track.json").exists():
            old = json.loads((out / "track.json").read_text())
            if _effective(old.get("options")) != _effective(self.meta["options"]) or old.get("dataset") != self.meta["dataset"]:
                raise InputError(f"{out} holds a run with other settings; resume needs the same dataset and options")
            # (runs written before the settings were recorded cannot be checked and are continued)
            recorded = old.get("sampler_settings")
            if recorded is not None and _legacy_settings(recorded) != self.meta["sampler_settings"]:
                raise InputError(f"{out} holds a run whose sampler settings differ from preset {opts.preset!r} as "
                                 "it reads now (the preset was edited since); resume needs the same settings: "
                                 "track into a new folder, or without --resume")
            self.rows = _read_frames(self.frames_path)
            self.resumed_from = len(self.rows)
        self.file = None

    def open(self) -> None:
        """Restore the state after the finished frames (read by the constructor) and start writing."""
        rows, out, env, predictor = self.rows, self.out, self.env, self.predictor
        if rows:
            st = np.load(self.state_path)
            if int(st["frame"]) != rows[-1]["frame"]:
                raise FormatError(self.state_path, f"particle state is of frame {int(st['frame'])}, the last "
                                  f"finished frame is {rows[-1]['frame']}; cannot resume")
            if env is not None:
                env.resume(rows[-1]["frame"])
            previous = None
            if predictor is not None:
                _restore_predictor(out, rows[-1]["frame"], predictor, str(st["predictor"]), self.opts.learn)
                previous, blk = self.layers(rows[-1]["frame"])      # for the no-motion test
                # filtered as that frame was: a rough start learns its colours after its first frame
                rough_first = self.opts.init == "default" and rows[-1]["frame"] == self.first
                if env is not None and not rough_first:
                    images = self.data.images(rows[-1]["frame"])
                    before = torch.tensor(rows[-2]["reduced"], dtype=torch.float64) if len(rows) > 1 else self.x0
                    previous = env.layers(images, previous, blk, self.near_body(images, before))[0]
            self.tracker.restore(ParticleSet(*(torch.from_numpy(st[k]) for k in ("x", "errors", "log_w"))),
                                 torch.from_numpy(st["last"]), previous,
                                 [torch.tensor(r["reduced"], dtype=torch.float64) for r in rows],
                                 [r["shape_error"] / r["foreground"] for r in rows if r["foreground"]],
                                 [r["residual"] for r in rows if r.get("residual") is not None])
        out.mkdir(parents=True, exist_ok=True)
        _atomic_json(out / "track.json", self.meta)
        if predictor is not None and self.opts.learn:
            predictor.log = open(out / "graph_log.jsonl", "a" if rows else "w")
        self.file = open(self.frames_path, "w")
        self.file.write("".join(json.dumps(r) + "\n" for r in rows))    # drops a torn last line
        self.file.flush()

    @property
    def next_frame(self) -> int:
        """The frame :meth:`step` tracks next (frames run backwards with ``opts.reverse``)."""
        if self.opts.reverse:
            return self.stop - 1 - len(self.rows)
        return self.opts.start + len(self.rows)

    @property
    def total(self) -> int:
        """The number of frames of the run's range."""
        return self.stop - self.opts.start

    def layers(self, t: int):
        """Frame t's foreground and blocking layers without the other people."""
        fg, blk = self.data.foreground(t), self.blocking
        for others in self.others:
            fg, blk = others.remove(t, fg, blk)
        return fg, blk

    def near_body(self, images, reduced: torch.Tensor | None = None) -> list[np.ndarray] | None:
        """``--complete-foreground``: the pixels of RGB ``images`` near the last estimate (or the
        reduced pose ``reduced``) that look like its parts (None when it is off)."""
        if not self.opts.complete_foreground:
            return None
        if self._near is None:
            from .environment import ForegroundCompletion
            self._near = ForegroundCompletion(self.env.model, self.data.cameras, self.opts.complete_foreground)
        x = self.tracker.last if reduced is None else reduced
        return self._near.pixels(images, self.tracker.space.to_full(x[None].double(), self.template)[0])

    def step(self) -> FrameResult:
        """Track the next frame and write it (frames.jsonl, state.npz)."""
        t, env, opts = self.next_frame, self.env, self.opts
        fg, blk = self.layers(t)
        images = colour = None
        if env is not None:
            images = self.data.images(t)                                 # read once per frame
            if env.learned_at is None and opts.init != "default":        # learn from the initial pose
                env.learn(t, self.template, images, fg, blk)
            if env.learned_at is not None:
                fg, blk = env.layers(images, fg, blk, self.near_body(images))
                colour = images
        r = self.tracker.track(t, fg, blk, self.refine if t == self.first else 1, images=colour)
        if env is not None:
            env.learn(t, r.pose, images, fg, blk)
        row = _row(r)
        self.file.write(json.dumps(row) + "\n")
        self.file.flush()
        _save_state(self.state_path, t, self.tracker)
        self.rows.append(row)
        return r

    def finish(self, rows: list[dict] | None = None, *, overlay: bool | None = None,
               extra: dict | None = None) -> TrackSummary:
        """Close the run and write its exports (after its last frame): of its own frames, or of
        ``rows`` in their place (the merged passes of :mod:`.two_pass`); ``overlay`` overrides
        ``opts.overlay``; ``extra`` joins summary.json."""
        if not self.file.closed:
            self.file.close()
            _close_log(self.predictor)
            _save_graph(self.out, self.predictor, self.opts)
        summary = _export(self.out, self.rows if rows is None else rows, self.model, self.data, self.opts,
                          self.meta, complete=True, overlay=overlay, extra=extra)
        summary.resumed_from = self.resumed_from
        return summary

    def interrupted(self) -> str:
        """Close an interrupted run, write the exports of its finished frames; the message to show."""
        self.file.close()
        _export(self.out, self.rows, self.model, self.data, self.opts, self.meta, complete=False)
        _close_log(self.predictor)          # before the graph so far is saved: that is not logged
        _save_graph(self.out, self.predictor, self.opts)
        return (f"interrupted after frame {self.next_frame - 1}; {len(self.rows)} frames kept in {self.out}; "
                "run again with --resume to continue"
                + ("; the motion graph so far is in motion_graph.npz" if self.predictor is not None and self.opts.learn
                   else ""))


def track(dataset: str | Path, out: str | Path, opts: TrackOptions = TrackOptions(), *,
          resume: bool = False, progress: bool = True) -> TrackSummary:
    """Track a dataset (scene or mask folder) into the result folder ``out``."""
    if opts.people:
        raise InputError("several people are tracked together by track_people(), not track()")
    run = TrackRun(dataset, out, opts, resume)
    follow(run, progress, "tracking" + (" forwards" if opts.two_pass else ""))
    if not opts.two_pass:
        return run.finish()
    from .two_pass import backward_pass
    return backward_pass(run, dataset, resume, progress)


def follow(run: TrackRun, progress: bool, desc: str) -> None:
    """Open ``run`` and track its remaining frames, with a progress bar; on Ctrl-C write the
    finished frames' exports, say how to resume, and raise again."""
    run.open()
    bar = tqdm(range(len(run.rows), run.total), desc=desc, unit="frame", disable=not progress,
               initial=len(run.rows), total=run.total)
    try:
        for _ in bar:
            r = run.step()
            bar.set_postfix(err=f"{r.relative_error:.3f}", ms=f"{1000 * r.seconds:.0f}")
    except KeyboardInterrupt:
        bar.close()
        print(run.interrupted())
        raise
    bar.close()


def track_people(dataset: str | Path, out: str | Path, opts: TrackOptions, *,
                 resume: bool = False, progress: bool = True) -> dict[int, TrackSummary]:
    """Track the people ``opts.people`` of a synthetic scene together (thesis 5.3.4), one result
    folder each, ``out/person<P>``.

    Frame by frame, each person is tracked in the listed order on the foreground without the
    others' silhouettes (widened by 2 px, removed and blocked as by ``exclude``): the people
    tracked before it in this frame at their new estimates, the others at their last ones (at
    the first frame, their initial poses).  Where the person's own last estimate covers such a
    pixel nearer to the camera than the others, the pixel stays its foreground (it stands in
    front of them there).  Every other option applies to every person.
    ``resume`` continues each person's run; the one that lags catches up first, so the poses
    are those of an uninterrupted run.  Writes ``out/people.json`` (the people and their folders).
    """
    from dataclasses import replace

    from .environment import LiveBody, OtherPeople
    people = [int(p) for p in opts.people]
    if opts.two_pass or opts.reverse:
        raise InputError("--two-pass tracks one person; track the people one by one (--person, --exclude)")
    if len(people) < 2 or len(set(people)) != len(people):
        raise InputError(f"joint tracking needs two or more different people, got {people}")
    if opts.person:
        raise InputError("--person and --people exclude each other: --people tracks every listed person")
    if not isinstance(open_dataset(dataset, opts.fps), SceneData):
        raise InputError("--people needs a synthetic scene (other datasets hold no ground truth per person)")
    out = Path(out)
    runs = {p: TrackRun(dataset, out / f"person{p}", replace(opts, person=p), resume) for p in people}
    live = {p: LiveBody(r.model, r.scale, r.data.cameras, r.template, {row["frame"]: row["pose"] for row in r.rows})
            for p, r in runs.items()}
    for i, p in enumerate(people):       # the people before p in a frame are seen at that frame, the rest one before
        runs[p].others.append(OtherPeople([live[q].view(lag=int(j > i)) for j, q in enumerate(people) if q != p],
                                          runs[p].data.cameras, me=live[p].view(lag=1)))
    for r in runs.values():
        r.open()
    _atomic_json(out / "people.json", {"format": "torchmocap-people", "dataset": str(Path(dataset).resolve()),
                                       "people": people, "runs": {str(p): f"person{p}" for p in people}})
    first = min(r.next_frame for r in runs.values())
    stop = max(r.stop for r in runs.values())
    bar = tqdm(range(first, stop), desc=f"tracking {len(people)} people", unit="frame", disable=not progress,
               initial=first - opts.start, total=stop - opts.start)
    try:
        for t in bar:
            for p in people:                  # a person the interruption left behind catches up first
                if runs[p].next_frame == t:
                    live[p].record(t, runs[p].step().pose)
    except KeyboardInterrupt:
        bar.close()
        for r in runs.values():
            print(r.interrupted())
        raise
    bar.close()
    return {p: r.finish() for p, r in runs.items()}


def _close_log(predictor) -> None:
    if predictor is not None and predictor.log is not None:
        predictor.log.close()
        predictor.log = None


def _save_graph(out: Path, predictor, opts: TrackOptions) -> None:
    if predictor is not None and opts.learn:
        predictor.finish()
        predictor.graph.save(out / "motion_graph.npz")


#: flags of the recovery search and of the pass a two-pass run kept, which
#: :attr:`TrackSummary.flagged` does not count
RECOVERY_FLAGS = {"retried", "recovered", "proposed", "refined", "backward"}


def _row(r: FrameResult) -> dict:
    return {"frame": r.frame, "pose": r.pose.tolist(), "reduced": r.reduced.tolist(),
            "evaluations": r.evaluations, "seconds": round(r.seconds, 6), "shape_error": r.shape_error,
            "foreground": r.foreground, "relative_error": r.relative_error, "flags": r.flags, "mode": r.mode,
            "residual": r.residual}


def mode_summary(rows: list[dict]) -> dict:
    """Per tracking mode: share of frames, mean seconds and evaluations per frame."""
    out = {}
    for mode in sorted({r.get("mode", "uninformed") for r in rows}):
        sel = [r for r in rows if r.get("mode", "uninformed") == mode]
        out[mode] = {"frames": len(sel), "share": len(sel) / len(rows),
                     "seconds_per_frame_mean": float(np.mean([r["seconds"] for r in sel])),
                     "evaluations_per_frame": float(np.mean([r["evaluations"] for r in sel]))}
    return out


def _export(out: Path, rows: list[dict], model: BodyModel, data, opts: TrackOptions, meta: dict,
            complete: bool, overlay: bool | None = None, extra: dict | None = None) -> TrackSummary:
    """Write the pose files, statistics, errors and overlay (``overlay``, default
    ``opts.overlay``) of the finished frames ``rows`` (in the order tracked; the files list
    them by frame); ``extra`` joins summary.json."""
    if not rows:
        return TrackSummary(out, 0, 0, float("nan"), float("nan"), None, 0, preset=opts.preset)
    secs = np.array([r["seconds"] for r in rows])                 # the first tracked frame first
    rows = sorted(rows, key=lambda r: r["frame"])
    poses = torch.tensor([r["pose"] for r in rows], dtype=torch.float64)
    fps = data.fps
    save_pose_sequence(out / "poses.npz", PoseSequence(poses, model.lengths, fps))
    final = poses
    if opts.smooth and len(poses) > 1:
        final = smooth_poses(model, poses, opts.smooth)
        save_pose_sequence(out / "poses_smoothed.npz", PoseSequence(final, model.lengths, fps))
    export_bvh(out / "poses.bvh", model, final, fps)
    export_kitchen_csv(out / "poses.csv", model, final, fps)
    with open(out / "stats.csv", "w") as f:
        f.write("frame,evaluations,seconds,shape_error,foreground,relative_error,mode,flags\n")
        for r in rows:
            f.write(f"{r['frame']},{r['evaluations']},{r['seconds']:.6f},{r['shape_error']},{r['foreground']},"
                    f"{r['relative_error']:.5f},{r.get('mode', 'uninformed')},{' '.join(r['flags'])}\n")
    evals = np.array([r["evaluations"] for r in rows])
    summary = TrackSummary(out, len(rows), 0, float(np.median(secs[1:] if len(secs) > 1 else secs)),
                           float(evals.mean()), None, sum(1 for r in rows if set(r["flags"]) - RECOVERY_FLAGS),
                           mode_summary(rows), sum("retried" in r["flags"] for r in rows),
                           sum("recovered" in r["flags"] for r in rows), opts.preset)
    if isinstance(data, SceneData):
        from ..evaluate.metrics import joint_errors, summarise
        from ..evaluate.plots import plot_errors
        frames = [r["frame"] for r in rows]
        err = joint_errors(model, final, data.joints[frames])
        mean, mx = err.mean(1).numpy(), err.max(1).values.numpy()
        np.savetxt(out / "errors.csv", np.c_[frames, mean, mx],
                   delimiter=",", header="frame,mean_mm,max_mm", comments="", fmt=["%d", "%.2f", "%.2f"])
        summary.errors = summarise(err).as_dict()
        plot_errors(out / "errors.png", {opts.preset: (mean, mx)},
                    fps=fps, first=frames[0], title=f"{opts.preset}: joint errors against ground truth")
    if opts.overlay if overlay is None else overlay:
        _overlay(out / "overlay.mp4", rows, model, data, meta)
    _atomic_json(out / "summary.json", {"frames": len(rows), "seconds_per_frame_median": summary.seconds_per_frame,
                                        "evaluations_per_frame": summary.evaluations_per_frame,
                                        "seconds_per_frame_mean": float(secs.mean()),
                                        "flagged_frames": summary.flagged, "retried_frames": summary.retried,
                                        "recovered_frames": summary.recovered, "modes": summary.modes,
                                        "joint_errors_mm": summary.errors, **(extra or {})})
    _atomic_json(out / "track.json", {**meta, "complete": complete and len(rows) == meta["frames"][1] - meta["frames"][0]})
    return summary


def _overlay(path: Path, rows: list[dict], model: BodyModel, data, meta: dict) -> None:
    from ..body.outer import OuterShape
    from ..render.overlay import OverlayVideo, overlay_tile
    from ..render.silhouette import SilhouetteRenderer
    renderer = SilhouetteRenderer(data.cameras, OuterShape(model.tables).primitives(model.lengths, meta["scale"]))
    video = OverlayVideo(path, data.fps)
    names = [c.name for c in data.cameras]
    try:
        for r in tqdm(rows, desc="overlay", unit="frame", leave=False):
            kin = model(torch.tensor([r["pose"]], dtype=torch.float64))
            masks = renderer.render(kin)[0].numpy()
            fg = data.foreground(r["frame"])
            md = [masks[c, :m.shape[0], :m.shape[1]] for c, m in enumerate(fg)]
            cap = f"frame {r['frame']}  e_s/|F| {r['relative_error']:.3f}"
            video.write(overlay_tile(fg, md, names, cap))
    finally:
        video.close()
