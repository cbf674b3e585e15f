"""The layered environment model inside a tracking run (thesis 5.2, with the appearance model
of 5.1.2): each frame's foreground masks and blocking layers pass through eqs 5.7-5.9 with the
human appearance mask I_H of the colour images before the particles are scored.

The appearance model learns from the initial pose on the first frame (or, starting from the
rough default pose, from the first frame's estimate) and is refined from the estimate every
``refresh`` frames; only pixels of the filtered foreground that are not blocked teach it, and
its outlier gate keeps a bad estimate from teaching it the background.  It is saved to
``appearance.npz`` in the result folder whenever it changes (the one before is kept as
``appearance.previous.npz``), and ``--resume`` reads the newest one learned no later than the
last finished frame, so a resumed run gives the same poses as an uninterrupted one.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.outer import OuterShape
from ..errors import InputError
from ..observe.appearance import AppearanceModel
from ..observe.layers import environment_layers


class EnvironmentFilter:
    """Eqs 5.7-5.9 per frame with an appearance model learned along the run.

    Args:
        data: the dataset (needs ``images(t)``: one RGB image per camera); model, scale: the
        tracking body; refresh: frames between refinements (0: learn once); path: where the
        model is saved (``appearance.npz``).
    """

    def __init__(self, data, model: BodyModel, scale: float, refresh: int, path: Path):
        if getattr(data, "images", lambda t: None)(0) is None:
            raise InputError(f"{data.root}: the environment model needs colour images "
                             "(images/<camera>/NNNNNN.png); this dataset has masks only")
        if refresh < 0:
            raise InputError(f"--appearance-refresh must be >= 0, got {refresh}")
        self.data = data
        self.refresh = int(refresh)
        self.path = path
        self.previous = path.with_name(path.stem + ".previous.npz")
        self.model = AppearanceModel(model, OuterShape(model.tables).primitives(model.lengths, scale))
        self.learned_at: int | None = None

    def resume(self, last_frame: int) -> None:
        """Continue a run after ``last_frame``: read the model as it was after that frame."""
        for p in (self.path, self.previous):
            frame = self.model.load(p) if p.exists() else None
            if frame is not None and frame <= last_frame:
                self.learned_at = frame
                return
        raise InputError(f"{self.path}: no saved appearance model of frame <= {last_frame}; "
                         "cannot resume this run with the environment model, start it again")

    def layers(self, images, foreground, blocking, near=None) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``(I'_F, I''_B)`` of a frame from its RGB ``images`` (the model must have learned).
        ``near``: None, or ``(H, W)`` bool per camera, pixels that join I_F first where they are
        not blocked (:meth:`ForegroundCompletion.pixels`)."""
        if near is not None:
            usable = near if blocking is None else [n & np.asarray(b, bool) for n, b in zip(near, blocking)]
            foreground = [np.asarray(f, bool) | u for f, u in zip(foreground, usable)]
        return environment_layers(foreground, [self.model.human_mask(im) for im in images], blocking)

    def learn(self, t: int, pose: torch.Tensor, images, foreground, blocking) -> None:
        """Learn from frame t (RGB ``images``) with pose ``(87,)`` if it is the first frame or a
        refresh frame; ``foreground``/``blocking``: the frame's (filtered) layers, restricting
        the samples."""
        due = self.learned_at is None or (self.refresh and t - self.learned_at >= self.refresh)
        if not due:
            return
        use = foreground if blocking is None else [np.asarray(f, bool) & np.asarray(b, bool)
                                                   for f, b in zip(foreground, blocking)]
        self.model.observe(pose, images, self.data.cameras, use, refine=self.learned_at is not None)
        if self.model.observed == 0:
            raise InputError(f"frame {t}: the appearance model learned nothing (is the body inside "
                             "the foreground of the colour images?)")
        self.learned_at = t
        if self.path.exists():
            self.path.replace(self.previous)
        self.model.save(self.path, t)


class ForegroundCompletion:
    """Body pixels a background model missed, found again by colour: near each body part of
    the last estimate (within ``margin`` px of its silhouette), the pixels whose colour
    resembles that part's learned colours join I_F.  Where the part's colours are not
    distinctive -- they also match more than ``ring_share`` of the pixels around it that are
    away from the body (within ``4 * margin`` px of the part, beyond ``margin`` px of the whole
    body) -- the part adds nothing in that camera.  Distances are Euclidean, in pixels.

    Args:
        appearance: the run's appearance model; cameras: the cameras; margin: see above;
        ring_share: see above.
    """

    def __init__(self, appearance: AppearanceModel, cameras, margin: int, ring_share: float = 0.05):
        from ..render.silhouette import SilhouetteRenderer
        if margin < 1:
            raise InputError(f"--complete-foreground needs a margin of >= 1 px, got {margin}")
        self.appearance, self.cameras, self.margin = appearance, list(cameras), int(margin)
        self.renderer = SilhouetteRenderer(self.cameras, appearance.ellipsoids)
        self.ring_share = float(ring_share)
        self._luts, self._version = {}, -1

    def _part_luts(self) -> dict:
        """``{part: (32768,) bool}`` of the parts with counting triangles."""
        from ..observe.colour import similar_lut
        if self._version != self.appearance.version:
            dist, parts = self.appearance.distributions(), self.appearance.face_parts
            self._luts = {}
            for p in np.unique(parts):
                d = dist[parts == p]
                d = d[(d != 0).all(1)]
                if len(d):
                    self._luts[int(p)] = similar_lut(d, self.appearance.settings.luminance)
            self._version = self.appearance.version
        return self._luts

    @staticmethod
    def _distance(mask: np.ndarray) -> np.ndarray:
        """``(H, W)`` float32 Euclidean distance (px) of every pixel to the nearest pixel of ``mask``."""
        return cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)

    def pixels(self, images, pose: torch.Tensor) -> list[np.ndarray]:
        """``(H, W)`` bool per camera: the pixels to add, for RGB ``images`` and the ``(87,)`` pose."""
        from ..observe.colour import hls_bins, voxel_index
        luts = self._part_luts()
        with torch.no_grad():
            kin = self.appearance.model(pose.detach().double().reshape(1, -1))
            whole = self.renderer.render(kin)[0].numpy().astype(np.uint8)
            per_part = {p: self.renderer.render(kin, [p])[0].numpy().astype(np.uint8) for p in luts}
        out = []
        reach = 4 * self.margin
        for c, (cam, img) in enumerate(zip(self.cameras, images)):
            w, h = cam.size
            vox = voxel_index(hls_bins(np.asarray(img, np.uint8)))
            body = self._distance(whole[c, :h, :w]) <= self.margin
            add = np.zeros((h, w), bool)
            for p, lut in luts.items():
                x, y, bw, bh = cv2.boundingRect(per_part[p][c, :h, :w])
                if not bw:
                    continue
                box = (slice(max(y - reach, 0), y + bh + reach), slice(max(x - reach, 0), x + bw + reach))
                d = self._distance(per_part[p][c, :h, :w][box])     # every pixel within reach is in the box
                ring = (d <= reach) & ~body[box]
                match = lut[vox[box]]
                if not ring.any() or match[ring].mean() > self.ring_share:
                    continue
                add[box] |= match & (d <= self.margin)
            out.append(add)
        return out


COLOUR_TERMS = ("head", "body", "off")


class ColourTerm:
    """The appearance error e_a (eq 5.1) of particles and its weight (eqs 5.2-5.4).

    ``parts="head"`` (the thesis's recommendation) scores the head ellipsoid only, ``"body"``
    every ellipsoid (each on its own, see :mod:`torchmocap.render.colour`).  The term applies
    to the layers of stages that estimate parameters of those parts (with the head: the head's
    own partition, and the first APF, whose parameters include the head's) and render them;
    other layers, and the re-weighting of merged branches, weigh by shape alone.

    Args:
        appearance: the appearance model (its current distributions are used); renderer: the
        tracker's silhouette renderer (cameras); fk: the tracker's forward kinematics; space:
        its d.o.f. set.
    """

    def __init__(self, appearance: AppearanceModel, renderer, fk, space, parts: str = "head",
                 alpha: float = 0.7, beta: float = 0.3):
        if parts not in COLOUR_TERMS[:2]:
            raise InputError(f"unknown colour term {parts!r}; choose one of {COLOUR_TERMS}")
        self.appearance, self.renderer, self.fk = appearance, renderer, fk
        self.alpha, self.beta = float(alpha), float(beta)
        ell = renderer.ellipsoids
        names = appearance.model.tables.part_names
        self.ellipsoids = [e for e, p in enumerate(ell.parts.tolist()) if parts == "body" or names[p] == "KO"]
        self.parts = frozenset(int(ell.parts[e]) for e in self.ellipsoids)
        self.params = frozenset(i for i in range(space.dim) if set(space.parts_of([i])) & self.parts)
        self._sub = ell.subset(sorted(self.parts))
        self._surface, self._version = None, -1
        self._bits = self._blocking = None

    def prepare(self, images: list[np.ndarray], blocking: list[np.ndarray] | None) -> None:
        """The frame's colour masks C_I and usable pixels (zero padded to the largest camera)."""
        sizes = self.renderer.sizes
        H, W = int(sizes[:, 1].max()), int(sizes[:, 0].max())
        self._bits = np.zeros((len(sizes), H, W, 3), np.uint32)
        self._blocking = np.zeros((len(sizes), H, W), bool)
        for c, img in enumerate(images):
            h, w = img.shape[:2]
            self._bits[c, :h, :w] = self.appearance.test_colours(img)
            self._blocking[c, :h, :w] = True if blocking is None else np.asarray(blocking[c], bool)
        if self._version != self.appearance.version:
            self._surface = self.appearance.surface_colours(self.ellipsoids)
            self._version = self.appearance.version

    def applies(self, parts, params) -> bool:
        """Whether a layer rendering ``parts`` (None: all) that estimates ``params`` weighs colour."""
        return bool(params) and bool(self.params & set(params)) and (parts is None or self.parts <= set(parts))

    def errors(self, x: torch.Tensor) -> torch.Tensor:
        """``(N,)`` e_a of reduced poses ``x (N, D)`` (1 where no learned colour is visible)."""
        from ..render.colour import colour_counts
        from ..render.conics import posed_ellipsoids
        with torch.no_grad():
            centres, axes = posed_ellipsoids(self.fk(x), self._sub)
        m = self.renderer.matrices
        proj, sim = colour_counts(centres.numpy(), axes.numpy(), m.KR, m.Kt, m.sizes, self._bits,
                                  self._blocking, self._surface)
        p, s = proj.sum(1), sim.sum(1)
        return torch.from_numpy(np.where(p > 0, 1.0 - s / np.maximum(p, 1), 1.0))

    def combine(self, shape_errors: torch.Tensor, appearance_errors: torch.Tensor) -> torch.Tensor:
        """Eqs 5.2-5.4 as errors: ``1 - (alpha w_s + beta w_a)`` (the sampler's weighting then
        maps them to [0, 1] as eq 4.27 does, which keeps the particles' order)."""
        from ..observe.weights import combine_weights, relative_weights
        return 1.0 - combine_weights(relative_weights(shape_errors.double()),
                                     relative_weights(appearance_errors.double()), self.alpha, self.beta)


class OtherPeople:
    """Other people of the scene as dynamic objects of this run (thesis 5.3.4): their projected
    silhouettes, widened by a margin, leave the foreground and are blocked before eqs 5.7-5.9
    (so eq 5.9 cannot unblock them), so that a second person's skin -- which the appearance
    model may well call human -- neither attracts nor penalises this person.

    With ``me`` (this run's own person, in a joint run) the removal knows who is in front: a
    pixel of another person's silhouette that ``me`` also covers, nearer to the camera than
    every other person there, stays this person's foreground (they stand in front of the other
    there), instead of being removed and blocked.

    Args:
        people: one source per person, with ``mask(t, camera)`` (the ``(H, W)`` silhouette at
        frame t, or None where it has none): :class:`.silhouettes.TrackSilhouettes` of finished
        tracks (:meth:`from_runs`) or :meth:`LiveBody.view` of a joint run; cameras: this run's
        cameras; me: None, or a :meth:`LiveBody.view` of this person (its last estimate); with
        it, every source also needs ``depth(t, camera, pixels)``.
    """

    def __init__(self, people, cameras, me=None):
        self.people = list(people)
        self.sizes = [tuple(c.size) for c in cameras]
        self.me = me

    @classmethod
    def from_runs(cls, runs, cameras, margin: int = 2) -> "OtherPeople":
        """The people of finished tracks (result folders of ``track``: ``poses.npz``, ``track.json``)."""
        from .silhouettes import TrackSilhouettes
        return cls([TrackSilhouettes(run, cameras, margin) for run in runs], cameras)

    def silhouettes(self, t: int) -> list[np.ndarray]:
        """``(H, W)`` bool per camera: where the other people are at frame t (their tracks'
        poses; nothing for a person whose track does not cover t)."""
        out = [np.zeros((h, w), bool) for w, h in self.sizes]
        for person in self.people:
            for c in range(len(out)):
                m = person.mask(t, c)
                if m is not None:
                    out[c] |= m
        return out

    def _in_front(self, t: int, c: int, other: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool: pixels of ``other`` (camera c) where ``me`` is nearer than everyone else."""
        mine = self.me.mask(t, c)
        ys, xs = np.nonzero(other & mine)
        front = np.zeros_like(other)
        if len(ys):
            pix = np.c_[xs, ys].astype(float)
            nearest = np.min([p.depth(t, c, pix) for p in self.people], axis=0)
            front[ys, xs] = self.me.depth(t, c, pix) < nearest
        return front

    def remove(self, t: int, foreground, blocking):
        """``(foreground, blocking)`` of frame t without the other people (blocked there)."""
        other = self.silhouettes(t)
        if self.me is not None:
            other = [o & ~self._in_front(t, c, o) for c, o in enumerate(other)]
        fg = [np.asarray(f, bool) & ~o for f, o in zip(foreground, other)]
        if blocking is None:
            return fg, [~o for o in other]
        return fg, [np.asarray(b, bool) & ~o for b, o in zip(blocking, other)]


class LiveBody:
    """One person of a joint run (:func:`.run.track_people`) at the estimates recorded so far,
    drawn for the other people's runs.

    Args:
        model, scale: the person's tracking body; cameras: the cameras to draw into; initial:
        the ``(87,)`` initial pose (used before the first estimate); poses: ``{frame: (87,)}``
        estimates already finished (a resumed run); margin: dilation in pixels.
    """

    def __init__(self, model: BodyModel, scale: float, cameras, initial: torch.Tensor,
                 poses: dict | None = None, margin: int = 2):
        from .silhouettes import BodySilhouettes
        self.body = BodySilhouettes(model, scale, cameras, margin)
        self.initial = torch.as_tensor(initial, dtype=torch.float64)
        self.poses = {int(t): torch.as_tensor(p, dtype=torch.float64) for t, p in (poses or {}).items()}

    def record(self, t: int, pose: torch.Tensor) -> None:
        """The estimate of frame t."""
        self.poses[int(t)] = pose.detach().double()

    def pose_at(self, t: int) -> torch.Tensor:
        """The latest estimate of a frame <= t (the initial pose if there is none)."""
        if t in self.poses:
            return self.poses[t]
        done = [k for k in self.poses if k <= t]
        return self.poses[max(done)] if done else self.initial

    def view(self, lag: int) -> "_LiveView":
        """A source for :class:`OtherPeople` that draws, at frame t, the estimate of frame
        ``t - lag`` or the latest before it (lag 1: the person is tracked after the viewer)."""
        return _LiveView(self, int(lag))


class _LiveView:
    def __init__(self, body: LiveBody, lag: int):
        self.live, self.lag = body, lag

    def mask(self, t: int, camera: int) -> np.ndarray:
        return self.live.body.draw(self.live.pose_at(t - self.lag), camera)

    def depth(self, t: int, camera: int, pixels: np.ndarray) -> np.ndarray:
        return self.live.body.depth(self.live.pose_at(t - self.lag), camera, pixels)
