"""The pose tracker: a particle filter over the reduced pose, one sampler step per frame.

``Tracker(cameras, model, space, sampler)`` keeps the particle set between frames.
:meth:`Tracker.track` takes one frame's foreground masks (and optional blocking layers) and
returns a :class:`FrameResult`.  Every frame draws its random numbers from a generator seeded
by ``(seed, frame)``, so a run resumed from a saved particle set continues exactly as an
uninterrupted run would.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.kinematics_fast import FastKinematics
from ..body.outer import OuterShape
from ..body.pose import PoseSpace
from ..cameras.camera import Camera
from ..errors import InputError
from ..observe.masks import resize_masks, thick_residual
from ..render.silhouette import SilhouetteRenderer
from .config import SamplerConfig
from .limb_proposals import LimbProposer
from .particles import ParticleSet
from .sampler import Sampler


#: frames of relative shape errors the recovery test needs before it compares (preset ``recover``)
RECOVER_MIN_HISTORY = 5

#: (particles, std, first-stage layers) factors of the sampler of informed frames (thesis 6.2:
#: 200 of 800 particles, 4 of 10 layers, a quarter of the variance) and of frames without
#: motion (a sixth of the particles and of the variance)
LOW_VARIANCE = (1 / 4, 1 / 2, 0.4)
STILL = (1 / 6, 6 ** -0.5, 0.4)


@dataclass
class FrameResult:
    """One tracked frame.

    pose: ``(87,)`` full pose estimate; reduced: ``(D,)`` the same in the d.o.f. set.
    evaluations: particle evaluations spent; seconds: wall time of the frame.
    shape_error: e_s of the estimate (pixels, all cameras); foreground: COUNT(I_F) over cameras.
    flags: e.g. ``"empty"`` (no foreground in any camera: the last pose is held),
    ``"empty_camera"`` (some camera saw no foreground), ``"retried"`` (the fit was poor, the
    frame was searched again: the preset's ``recover``), ``"recovered"`` (and the second search
    fitted better), ``"refined"`` (and a further run of the sampler, ``recover.refine``, fitted
    better still).
    mode: ``"uninformed"`` (the full sampler), ``"informed"`` (predictions of a motion graph,
    then the low-variance sampler) or ``"still"`` (no motion: the minimal sampler), thesis Alg 6.1.
    residual: the thick mismatch of the estimate (pixels, :func:`~..observe.masks.thick_residual`)
    where the preset's ``recover.residual`` test ran (uninformed frames), else None.
    """

    frame: int
    pose: torch.Tensor
    reduced: torch.Tensor
    evaluations: int
    seconds: float
    shape_error: int
    foreground: int
    flags: list[str] = field(default_factory=list)
    mode: str = "uninformed"
    residual: int | None = None

    @property
    def relative_error(self) -> float:
        """e_s / COUNT(I_F): 0 is a perfect fit."""
        return self.shape_error / max(self.foreground, 1)


class FrameScore:
    """The score function of one frame's sampler steps (see :data:`.sampler.ScoreFn`): the
    tracker's shape error e_s, combined with the appearance weight (eqs 5.1-5.4) where the
    ``colour`` term applies; counts the particle evaluations.  Without the colour term it offers
    the fused annealing path (numba backend)."""

    def __init__(self, tracker: "Tracker", obs, colour=None, renderer=None):
        self.tracker = tracker
        self.renderer = renderer or tracker.renderer
        self.obs = obs
        self.colour = colour
        self.batch_relative = colour is not None     # errors relative to their batch (eq 5.4)
        self.evaluations = 0

    def __call__(self, x: torch.Tensor, parts, params=None) -> torch.Tensor:
        self.evaluations += x.shape[0]
        e = self.renderer.score_poses(x, self.tracker.fk, self.obs, parts).total.double()
        if self.colour is not None and self.colour.applies(parts, params):
            e = self.colour.combine(e, self.colour.errors(x))
        return e

    def fused_args(self, parts) -> tuple | None:
        if self.colour is not None or self.renderer.backend != "numba":
            return None
        return self.renderer.score_pose_args(self.tracker.fk, self.obs, parts)

    def count(self, n: int) -> None:
        self.evaluations += int(n)


def frame_generator(seed: int, frame: int, stream: int = 0) -> torch.Generator:
    """The random generator of one frame (independent of how the run was split up); ``stream``
    1 gives the backward pass of a two-pass run numbers of its own."""
    return torch.Generator().manual_seed(int(stream) * 2**62 + int(seed) * 1_000_003 + int(frame))


class Tracker:
    """Particle-filter pose tracking against silhouettes.

    Args:
        cameras: the calibrated cameras (their sizes must match the masks).
        model: the tracking body (its inner lengths).
        space: the d.o.f. set tracked; parameters outside it keep the template's values.
        sampler: the sampling strategy (:func:`~.config.load_sampler`).
        fps: frame rate (sets the motion model's sigma, eq 4.19, times the preset's ``sigma``
            factors).
        template: ``(87,)`` full pose supplying the inactive parameters.
        scale: outer-shape scale of the tracking body.
        seed: random seed; backend: rasteriser backend; stream: the random stream
            (:func:`frame_generator`; 1 for the backward pass of a two-pass run).
        predictor: a :class:`~torchmocap.motion.predict.MotionPredictor` for informed
            prediction (thesis Alg 6.1): frames without motion run the sampler with a sixth of
            its particles and variance, frames whose motion the graph knows start from its
            predictions and run it with a quarter of the particles and variance and 0.4 x the
            first stage's layers (the thesis's 200 particles and 4 layers for 800 and 10).
        score_scale, informed_scale: image scales (0 < s <= 1) at which the sampler of
            uninformed frames and the reduced samplers of informed and still frames score their
            particles: the masks are resized (a pixel is foreground where at least half its
            area is) and the cameras scaled.  At 0.5 a particle costs about half as much to
            score.  The graph's predictions and the reported shape error are scored at full
            resolution.  Not applied with the colour term.
    """

    def __init__(self, cameras: list[Camera], model: BodyModel, space: PoseSpace, sampler: SamplerConfig,
                 fps: float, template: torch.Tensor, *, scale: float = 1.0, seed: int = 0,
                 backend: str = "numba", predictor=None, score_scale: float = 1.0, informed_scale: float = 1.0,
                 stream: int = 0):
        self.model = model
        self.space = space
        self.template = template.detach().double().clone()
        self.seed, self.stream = int(seed), int(stream)
        ell = OuterShape(model.tables).primitives(model.lengths, scale)
        self.renderer = SilhouetteRenderer(cameras, ell, backend=backend)
        self.fk = FastKinematics(model, space, self.template)
        parents, sigma = model.parents.tolist(), sampler.motion_sigma(space.sigma(fps))
        self.sampler = Sampler(sampler, space, parents, sigma)
        self.predictor = predictor
        self.samplers = {"uninformed": self.sampler,
                         "informed": Sampler(sampler.scaled(*LOW_VARIANCE), space, parents, sigma),
                         "still": Sampler(sampler.scaled(*STILL), space, parents, sigma)}
        #: the second search of a poorly fitting frame (preset key ``recover``), and the relative
        #: shape errors and thick mismatches of the last frames that it compares with
        self.retry = (Sampler(sampler.scaled(1.0, sampler.recover_std), space, parents, sigma)
                      if sampler.recovers else None)
        #: limb candidates from the silhouettes that seed the second search (preset key ``proposals``)
        self.proposer = (LimbProposer(sampler.proposals, model, space, self.fk, self.renderer)
                         if self.retry is not None and sampler.proposals is not None else None)
        self._recent: deque[float] = deque(maxlen=sampler.recover_window)
        self._residuals: deque[int] = deque(maxlen=sampler.recover_window)
        self._previous_fg = None
        #: the image scale at which each mode's sampler scores (see the class docstring)
        self.scales = {"uninformed": float(score_scale), "informed": float(informed_scale),
                       "still": float(informed_scale)}
        self._scaled = {1.0: self.renderer}          # renderers of the scaled cameras, by scale
        for f in self.scales.values():
            self.renderer_at(f)                      # bad scales fail here, not in the first frame
        self.colour = None             # an environment.ColourTerm: the appearance weight (eqs 5.1-5.4)
        self.proposal = None           # a motion.proposal.NeuralProposal: candidates beside the graph's
        self.proposal_informs = False  # whether its candidates alone make a frame informed
        self.particles: ParticleSet | None = None
        self.hypotheses: torch.Tensor | None = None
        self.last: torch.Tensor | None = None

    def start(self, x0: torch.Tensor) -> None:
        """Begin from the reduced pose ``x0 (D,)`` or from ``(K, D)`` alternative hypotheses
        (e.g. headings), which the first tracked frame searches one by one, keeping the best;
        raises :class:`InputError` if a pose is outside the joint limits."""
        x0 = x0.detach().double().reshape(-1, self.space.dim)
        self.space.validate(x0, "initial pose")
        self.particles = ParticleSet.uniform(x0[:1].clone())
        self.hypotheses = x0.clone() if len(x0) > 1 else None
        self.last = x0[0].clone()

    def restore(self, particles: ParticleSet, last: torch.Tensor, previous_foreground=None,
                estimates: list[torch.Tensor] | None = None, relative_errors: list[float] | None = None,
                residuals: list[int] | None = None) -> None:
        """Continue from a saved particle set (see :mod:`.run`); the first-frame search over
        initial hypotheses is already done.  ``previous_foreground``: the last frame's masks
        (for the no-motion test of informed tracking); ``estimates``: the ``(D,)`` estimates
        of the finished frames, which rebuild the neural proposal's snippet history;
        ``relative_errors``: their :attr:`FrameResult.relative_error` (frames with foreground)
        and ``residuals`` their :attr:`FrameResult.residual` (where measured), the histories of
        the recovery tests."""
        self.particles = particles
        self.hypotheses = None
        self.last = last.double()
        self._recent.clear()
        self._recent.extend(float(e) for e in relative_errors or [])
        self._residuals.clear()
        self._residuals.extend(int(r) for r in residuals or [])
        if previous_foreground is not None:
            self._previous_fg = [np.asarray(f, bool) for f in previous_foreground]
        if self.proposal is not None:
            for x in estimates or []:
                self.proposal.observe(x)

    def renderer_at(self, f: float) -> SilhouetteRenderer:
        """The renderer of the cameras scaled by ``f`` (0 < f <= 1; made once)."""
        if f not in self._scaled:
            if not 0.0 < f < 1.0:
                raise InputError(f"an image scale for scoring must be in (0, 1], got {f}")
            r = SilhouetteRenderer([c.scaled(f) for c in self.renderer.cameras], self.renderer.ellipsoids,
                                   backend=self.renderer.backend)
            if (r.sizes < 8).any():
                raise InputError(f"image scale {f} leaves images of {r.sizes.tolist()} pixels; use a larger scale")
            self._scaled[f] = r
        return self._scaled[f]

    def score(self, x: torch.Tensor, obs, parts=None) -> torch.Tensor:
        """``(N,)`` float64 shape errors of reduced poses ``x (N, D)``."""
        return self.renderer.score_poses(x, self.fk, obs, parts).total.double()

    def track(self, frame: int, foreground, blocking=None, refine: int = 1, images=None) -> FrameResult:
        """Track one frame; ``refine`` > 1 runs the sampler that many times on it (used on the
        first frame when starting from a rough pose).  ``images``: the frame's RGB images, for
        the appearance weight when :attr:`colour` is set (shape alone without them)."""
        if self.particles is None:
            raise InputError("Tracker.start() must be called with an initial pose first")
        t0 = time.perf_counter()
        obs = self.renderer.observe(foreground, blocking)
        n_fg = int(obs.n_foreground.sum())
        flags = []
        if (obs.n_foreground == 0).any():
            flags.append("empty_camera")
        evaluations = 0
        mode, winner, residual = "uninformed", None, None
        if n_fg == 0:
            flags = ["empty"]
        else:
            gen = frame_generator(self.seed, frame, self.stream)
            colour = self.colour if images is not None else None
            if colour is not None:
                colour.prepare(images, blocking)

            score = FrameScore(self, obs, colour)
            if self.hypotheses is not None:
                # one sampler step from each hypothesis; keep the set whose best pose fits best
                sets = [self.sampler.step(ParticleSet.uniform(h[None].clone()), score, gen)
                        for h in self.hypotheses]
                fits = [float(self.score(self.sampler.estimate(p)[None], obs)[0]) for p in sets]   # by shape
                score.count(len(sets))
                self.particles = sets[int(np.argmin(fits))]
                self.hypotheses = None
            elif self.predictor is not None:
                mode, winner = self._inform(foreground, score)
            sampler = self.samplers[mode]
            step_score = score
            if self.scales[mode] != 1.0 and colour is None:
                r = self.renderer_at(self.scales[mode])
                step_score = FrameScore(self, r.observe(resize_masks(foreground, r.sizes), None if blocking is None
                                                        else resize_masks(blocking, r.sizes)), renderer=r)
            for _ in range(max(1, refine)):
                self.particles = sampler.step(self.particles, step_score, gen)
            self.last = sampler.estimate(self.particles)
            err = int(self.score(self.last[None], obs)[0])
            if mode == "uninformed":          # informed and still frames keep their cheaper search
                more, err, residual = self._recover(obs, n_fg, err, step_score, gen)
                flags += more
            evaluations = score.evaluations + (step_score.evaluations if step_score is not score else 0)
        reduced = self.last.clone()
        pose = self.space.to_full(reduced[None], self.template)[0]
        if self.predictor is not None:
            self.predictor.observe(frame, pose, mode if n_fg else "still", winner,
                                   joints=self.fk(reduced[None]).translations[0].numpy())
            self._previous_fg = [np.asarray(f, bool) for f in foreground]
        if self.proposal is not None:
            self.proposal.observe(reduced)
        if not n_fg:
            err = 0
        else:
            self._recent.append(err / n_fg)
        return FrameResult(frame, pose, reduced, evaluations, time.perf_counter() - t0, err, n_fg, flags,
                           mode if n_fg else "uninformed", residual)

    def _recover(self, obs, n_fg: int, err: int, score, gen) -> tuple[list[str], int, int | None]:
        """The preset's ``recover`` (uninformed frames): where the estimate fits ``recover_ratio``
        times worse (e_s relative to COUNT(I_F)) than the median of the last frames (of any mode),
        or leaves a mismatch ``recover_width`` px thick in some camera
        (:func:`~..observe.masks.thick_residual`) more than ``recover_residual`` pixels larger
        than the smallest of the last uninformed frames' (0 before there are
        ``RECOVER_MIN_HISTORY``) plus ``recover_spread`` times the excess of their median over
        that smallest, search the frame again from the set the sampler ended with, at
        ``recover_std`` times the diffusion, and keep the better fitting of the two sets.  The
        smallest recent mismatch is what every frame leaves (shadows or a ghost of the subject
        on real footage; nothing on clean masks), so that only a new mismatch calls for the
        search; the spread allows for masks whose noise changes the mismatch from frame to
        frame (spurious blobs), where the smallest alone would send every frame to the search.
        ``err``: the estimate's shape error e_s at full resolution.  Returns the frame's flags,
        the e_s of the estimate it keeps and that estimate's thick mismatch (None without the
        residual test).  The residual test costs one render (two where the second search fits
        better), the second search the evaluations of a frame.  With the preset's
        ``proposals`` (:mod:`.limb_proposals`) the second search starts from the set with limbs
        found in the silhouettes copied into some particles (flag ``proposed``), or, with their
        ``separate``, from the set as it is and then once more from the set with the limbs
        copied in (the evaluations of one more frame; each run kept where it fits better); with
        ``recover_refine`` the sampler then runs up to that many more times from the better set
        at its own diffusion, each run kept while it fits better (flag ``refined``; the
        evaluations of a frame each)."""
        cfg = self.sampler.config
        if self.retry is None:
            return [], err, None
        known = min(RECOVER_MIN_HISTORY, cfg.recover_window)          # frames of history the tests need
        poor = (cfg.recover_ratio > 0 and len(self._recent) >= known
                and err > cfg.recover_ratio * float(np.median(self._recent)) * n_fg)
        residual = self._residual(obs) if cfg.recover_residual > 0 else None
        if residual is not None:
            usual, spread = 0, 0.0
            if len(self._residuals) >= known:
                usual = min(self._residuals)
                spread = cfg.recover_spread * (float(np.median(self._residuals)) - usual)
            poor = poor or residual > usual + cfg.recover_residual + spread
        flags = []
        if poor:
            flags = ["retried"]
            start, proposed = self.particles, None
            if self.proposer is not None:
                injected, moved = self.proposer.inject(start, self.last, err, obs, score, gen)
                if moved:
                    flags.append("proposed")
                    if self.proposer.config.separate:
                        proposed = injected
                    else:
                        start = injected
            err, recovered = self._search(self.retry, start, score, gen, obs, err)
            if proposed is not None:
                err, kept = self._search(self.retry, proposed, score, gen, obs, err)
                recovered = recovered or kept
            refined = 0
            while refined < cfg.recover_refine:
                err, kept = self._search(self.sampler, self.particles, score, gen, obs, err)
                if not kept:
                    break
                refined += 1
            flags += ["recovered"] if recovered else []
            flags += ["refined"] if refined else []
            if residual is not None and (recovered or refined):
                residual = self._residual(obs)
        if residual is not None:
            self._residuals.append(residual)
        return flags, err, residual

    def _search(self, sampler: Sampler, start: ParticleSet, score, gen, obs, err: int) -> tuple[int, bool]:
        """Run ``sampler`` on the frame from ``start`` and keep its set and estimate where the
        estimate fits better than e_s ``err`` (full resolution); returns the kept e_s and whether
        the run was kept."""
        found = sampler.step(start, score, gen)
        x = sampler.estimate(found)
        e_s = int(self.score(x[None], obs)[0])
        if e_s >= err:
            return err, False
        self.particles, self.last = found, x
        return e_s, True

    def _residual(self, obs) -> int:
        """The thick mismatch (pixels) of the current estimate (:func:`~..observe.masks.thick_residual`)."""
        mask = self.renderer.render(self.fk(self.last[None]))[0].numpy()
        return thick_residual(obs, mask, self.sampler.config.recover_width)

    def _inform(self, foreground, score) -> tuple[str, int | None]:
        """Alg 6.1 lines 1-15: the mode of this frame and, for informed frames, the particle
        set of the last estimate and the graph's predictions (scored, weighted) and the vertex
        whose prediction fits best."""
        if self._previous_fg is not None and self.predictor.is_still(foreground, self._previous_fg):
            return "still", None
        last_full = self.space.to_full(self.last[None], self.template)[0]
        poses, src = self.predictor.predict(last_full)
        extra = self.proposal.propose(self.last) if self.proposal is not None else torch.empty(0, self.space.dim)
        if len(poses) == 0 and not (self.proposal_informs and len(extra)):
            return "uninformed", None
        x = torch.cat([self.last[None], self.space.clamp(self.space.from_full(poses)), extra.double()])
        errors = score(x, None)
        self.particles = self.samplers["informed"].weigh(x.numpy(), errors)
        if len(poses) == 0:
            return "informed", None
        return "informed", int(src[int(torch.argmin(errors[1:1 + len(poses)]))])



def standing_height(model: BodyModel) -> float:
    """Pelvis height (m) of the null pose standing with its soles on the floor (z = 0)."""
    kin = model(torch.zeros(1, model.full_dim, dtype=torch.float64))
    return float(-kin.joints[0, :, 2].min())            # part origins and endpoints (soles)


def locate_subject(cameras: list[Camera], foreground) -> np.ndarray:
    """World point ``(3,)`` closest (least squares) to the rays through the centroids of the
    foreground masks of all cameras that see any foreground (needs two)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    used = 0
    for cam, fg in zip(cameras, foreground):
        v, u = np.nonzero(np.asarray(fg))
        if len(u) == 0:
            continue
        d = cam.R.T @ cam.pixel_rays(np.array([[u.mean(), v.mean()]]))[0]     # world direction
        d = d / np.linalg.norm(d)
        c = cam.centre
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
        used += 1
    if used < 2:
        raise InputError("a rough initial pose needs foreground in at least two cameras in the first frame")
    return np.linalg.solve(A, b)


def rough_initial_poses(model: BodyModel, space: PoseSpace, cameras: list[Camera], foreground,
                        template: torch.Tensor, headings: int = 8) -> torch.Tensor:
    """``(headings, D)`` reduced hypotheses: the template's joint angles standing upright at the
    triangulated subject position, facing ``headings`` evenly spaced directions.  The tracker
    refines them (the thesis reports convergence from 0.5 m pelvis offsets)."""
    p = locate_subject(cameras, foreground)
    full = template.detach().double().clone()[None].repeat(headings, 1)
    full[:, 0] = float(p[0])
    full[:, 1] = float(p[1])
    full[:, 2] = standing_height(model)
    full[:, 3] = torch.arange(headings, dtype=torch.float64) * (2 * torch.pi / headings) - torch.pi
    full[:, 4:6] = 0.0
    return space.clamp(space.from_full(space.clamp_full(full)))
