"""Limb proposals from the silhouettes (ours, not the thesis's; preset key ``proposals``).

A limb lost by the tracker (an arm left behind by a fast swing) sits far outside the motion
model's reach, and the shape error has a narrow basin around the true limb: a limb a few
pixels wide scores nothing until it overlaps its own silhouette.  Local search does not find
it again; the silhouettes, though, show where it is.  For every limb of the preset:

1. the upper segment's parameters (an upper arm's swing with the shoulder blade, a thigh's)
   are drawn uniformly within the joint limits, the rest of the body held at the estimate, and
   each draw is scored by where its axis (points at 1/4 .. 4/4 of the segment) projects: +1 per
   camera and point on the foreground, +1 more where that foreground is not already covered by
   the rest of the body (a ``point score``, no rendering).  With ``probes`` P > 0 each draw is
   ranked by that score plus the best of P lower draws made for it (scored as in step 2): an
   upper arm in front of the torso scores alike in every direction, and only its forearm,
   sticking out in some camera, tells the directions apart;
2. the best draws keep their upper segment and draw the lower parameters (the upper torsion,
   the forearm or shank and foot), scored the same way on the lower and end segments (with
   probes, each kept draw's best probe joins its lower draws);
3. the best combined candidates are rendered with the whole body; the best of them, where it
   fits better than the estimate (or worse by at most the share ``tolerance`` of the
   estimate's shape error), is copied into a share of the particles (its limb's parameters
   only) before the second search of the frame (``recover``) starts.

Points are part origins of the body model: a limb's chain is the deepest part its upper
parameters rotate (``OAL``, ``OSL``) and the three parts below it (``UAL``, ``HAL``, ``FIL``).
The point scores of the draws run in the fused kernel of :mod:`.limb_kernels` (only the limb's
chain is posed again); :func:`point_scores` of :meth:`Limb.axis_points` of the whole body's FK
is its oracle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.kinematics import BodyModel, Kinematics
from ..body.kinematics_fast import FastKinematics
from ..body.pose import PoseSpace
from ..cameras.camera import CameraRig
from ..errors import InputError
from ..observe.masks import ForegroundObservation
from ..render.silhouette import SilhouetteRenderer
from .config import ProposalConfig
from .limb_kernels import ChainScorer
from .particles import ParticleSet

#: where along a segment its axis points lie (fractions from its first joint)
AXIS_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


@dataclass(frozen=True)
class Limb:
    """One limb of the proposals: reduced indices ``upper``, ``lower`` of its two parameter
    groups, part indices ``chain`` (4: the upper segment's part, the lower segment's, the end
    segment's, the tip) whose origins span its axis, ``rest``: the parts outside the limb, and
    ``path``: the parts from the limb's root (shoulder blade, thigh) to the tip, numbered one
    after another (parents first)."""

    upper: tuple[int, ...]
    lower: tuple[int, ...]
    chain: tuple[int, int, int, int]
    rest: tuple[int, ...]
    path: tuple[int, ...]

    def points(self, lower: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The axis points the upper draws (``lower`` False) or the lower draws are scored by,
        as ``(pa, pb, pf)`` of :func:`~.limb_kernels.chain_point_scores`: the upper segment's
        :data:`AXIS_FRACTIONS`, or the lower segment's and every second of the end segment's."""
        a, b, c, d = self.chain
        segs = [(b, c, AXIS_FRACTIONS), (c, d, AXIS_FRACTIONS[1::2])] if lower else [(a, b, AXIS_FRACTIONS)]
        pa = np.array([s for s, _, fs in segs for _ in fs], np.int64)
        pb = np.array([e for _, e, fs in segs for _ in fs], np.int64)
        return pa, pb, np.array([f for _, _, fs in segs for f in fs], np.float32)

    def axis_points(self, joints: torch.Tensor, lower: bool) -> torch.Tensor:
        """``(N, P, 3)`` the points of :meth:`points` on the part origins ``joints (N, J, 3)``
        (in torch: the oracle of the fused kernel's)."""
        a, b, c, d = self.chain
        if not lower:
            return axis_points(joints, a, b)
        return torch.cat([axis_points(joints, b, c), axis_points(joints, c, d)[:, 1::2]], 1)


def limb_of(model: BodyModel, space: PoseSpace, upper: tuple[int, ...], lower: tuple[int, ...]) -> Limb:
    """The :class:`Limb` of two groups of reduced parameters; raises :class:`InputError` where
    they are not the rotations of a chain of parts that ends in three single children."""
    names = list(model.tables.part_names)
    parents = model.parents.tolist()
    subtree = model.descendants

    def part(i: int) -> int:
        moved = space.parts_of([i])
        if len(moved) != 1:                    # coupled spine parameters move several parts
            raise InputError(f"limb proposals: {space.names[i]} is not a rotation of a body part")
        return moved[0]

    parts = [part(i) for i in upper + lower]
    ups = parts[:len(upper)]
    top = max(ups, key=lambda j: len(subtree[j]))          # the limb's root (shoulder blade, thigh)
    chain = [min(ups, key=lambda j: len(subtree[j]))]      # the upper segment (upper arm, thigh)
    for _ in range(3):
        kids = [j for j, p in enumerate(parents) if p == chain[-1]]
        if len(kids) != 1:
            raise InputError(f"limb proposals: part {names[chain[-1]]} must have exactly one child, "
                             f"it has {len(kids)}")
        chain.append(kids[0])
    outside = [j for j in parts if j not in subtree[top]]
    if outside:
        raise InputError(f"limb proposals: {', '.join(names[j] for j in outside)} is not below {names[top]}")
    rest = tuple(j for j in range(len(names)) if j not in subtree[top])
    path = [chain[-1]]
    while path[-1] != top:
        path.append(parents[path[-1]])
    path.reverse()
    if path != list(range(top, top + len(path))):        # the fused kernel poses a range of parts
        raise InputError(f"limb proposals: the parts from {names[top]} to {names[path[-1]]} are not numbered "
                         f"one after another in the body model's table")
    return Limb(tuple(upper), tuple(lower), tuple(chain), rest, tuple(path))


def axis_points(joints: torch.Tensor, a: int, b: int) -> torch.Tensor:
    """``(N, 4, 3)`` points at :data:`AXIS_FRACTIONS` of the way from part origin ``a`` to ``b``
    of ``joints (N, J, 3)``."""
    f = torch.tensor(AXIS_FRACTIONS, dtype=joints.dtype)
    return joints[:, a, None] + f[None, :, None] * (joints[:, b] - joints[:, a])[:, None]


def point_scores(rig: CameraRig, maps: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """``(N,)`` sums over cameras and points of ``maps (C, H_max, W_max)`` (per-pixel values,
    zero padded) at the nearest pixels of the projections of ``points (N, P, 3)``; points
    outside an image or behind its camera add 0."""
    uv, z = rig.project(points, return_depth=True)              # (N, C, P, 2), (N, C, P)
    uv = torch.round(uv).long()
    u, v = uv[..., 0], uv[..., 1]
    sizes = rig.sizes
    ok = (z > 0) & (u >= 0) & (v >= 0) & (u < sizes[None, :, None, 0]) & (v < sizes[None, :, None, 1])
    c = torch.arange(maps.shape[0])[None, :, None].expand_as(u)
    val = maps[c, v.clamp(0, maps.shape[1] - 1), u.clamp(0, maps.shape[2] - 1)]
    return (val * ok).sum((1, 2)).double()


class LimbProposer:
    """Limb candidates for the second search of a frame (see the module docstring).

    Args:
        config: the preset's ``proposals`` (:class:`~.config.ProposalConfig`).
        model, space: the tracking body and d.o.f. set; fk: their kinematics.
        renderer: the full-resolution silhouette renderer of the tracker.
    """

    def __init__(self, config: ProposalConfig, model: BodyModel, space: PoseSpace, fk: FastKinematics,
                 renderer: SilhouetteRenderer):
        self.config = config
        self.space = space
        self.fk = fk
        self.renderer = renderer
        self.rig = CameraRig(renderer.cameras)
        self.scorer = ChainScorer(fk, self.rig)
        self.limbs = [limb_of(model, space, up, low) for up, low in config.limbs]

    def maps(self, limb: Limb, estimate: torch.Tensor, obs: ForegroundObservation,
             frames: Kinematics | None = None) -> torch.Tensor:
        """``(C, H_max, W_max)`` int8: 1 on the foreground, 2 on foreground that the rest of
        the body at ``estimate (D,)`` (its kinematics ``frames``, if known) leaves uncovered,
        0 elsewhere."""
        rest = self.renderer.render(self.fk(estimate[None]) if frames is None else frames, limb.rest)[0].numpy()
        out = np.zeros(rest.shape, np.int8)
        for c, f in enumerate(obs.foreground):
            f = np.asarray(f, bool)
            h, w = f.shape
            out[c, :h, :w] = f.astype(np.int8) + (f & ~rest[c, :h, :w])
        return torch.from_numpy(out)

    def candidates(self, limb: Limb, estimate: torch.Tensor, obs: ForegroundObservation,
                   generator: torch.Generator) -> torch.Tensor:
        """``(render, D)`` candidate poses: ``estimate (D,)`` with the limb's parameters drawn
        and ranked by their point scores, best first (steps 1-2 of the module docstring)."""
        cfg, sp = self.config, self.space
        frames = self.fk(estimate[None])
        maps = self.maps(limb, estimate, obs, frames)
        base = (frames.rotations[0].numpy(), frames.translations[0].numpy())
        upper_points, lower_points = limb.points(False), limb.points(True)
        lo, hi = sp.lower, sp.upper

        def draw(x: torch.Tensor, cols: tuple[int, ...]) -> torch.Tensor:
            k = torch.tensor(cols)
            x[:, k] = lo[k] + (hi[k] - lo[k]) * torch.rand(len(x), len(k), generator=generator, dtype=torch.float64)
            return x

        def lower_scores(x: torch.Tensor) -> torch.Tensor:
            return self.scorer(x, base, limb.path, lower_points, maps)

        xa = draw(estimate[None].repeat(cfg.draws, 1), limb.upper)
        sa = self.scorer(xa, base, limb.path, upper_points, maps)
        rank, probes = sa, None
        if cfg.probes:                   # each upper draw ranked with the best of a few lower draws
            xp = draw(xa.repeat_interleave(cfg.probes, 0), limb.lower)
            s_probe = lower_scores(xp).view(cfg.draws, cfg.probes)
            best = s_probe.argmax(1)
            rank = sa + s_probe.max(1).values
            probes = xp.view(cfg.draws, cfg.probes, -1)[torch.arange(cfg.draws), best]
        keep = torch.argsort(rank, descending=True, stable=True)[:cfg.keep]
        xb = draw(xa[keep].repeat_interleave(cfg.lower_draws, 0), limb.lower)
        sb = sa[keep].repeat_interleave(cfg.lower_draws) + lower_scores(xb)
        if probes is not None:           # the kept draws' best probes compete as well, as ranked
            xb, sb = torch.cat([probes[keep], xb]), torch.cat([rank[keep], sb])
        return xb[torch.argsort(sb, descending=True, stable=True)[:cfg.render]]

    def inject(self, particles: ParticleSet, estimate: torch.Tensor, error: float, obs: ForegroundObservation,
               score, generator: torch.Generator) -> tuple[ParticleSet, int]:
        """``particles`` with, for every limb whose best rendered candidate fits better than
        ``estimate (D,)`` (shape error ``error`` at full resolution; with the ``tolerance`` t,
        an error below (1 + t) ``error``), that candidate's limb
        parameters copied into each particle with probability ``share``, those particles scored
        again with ``score`` (the frame's :class:`~.tracker.FrameScore`, which also counts the
        candidates' renders) so that the search's elitism can keep the best of them (with a
        batch-relative score, the colour term, every particle is scored again by shape, as
        merged branches are); and the number of limbs that were copied."""
        better = []
        for limb in self.limbs:
            cand = self.candidates(limb, estimate, obs, generator)
            errors = self.renderer.score_poses(cand, self.fk, obs).total.double()
            score.count(len(cand))
            k = int(torch.argmin(errors))
            if float(errors[k]) < error * (1.0 + self.config.tolerance):
                better.append((torch.tensor(limb.upper + limb.lower), cand[k]))
        if not better:
            return particles, 0
        x = particles.x.clone()
        changed = torch.zeros(len(x), dtype=torch.bool)
        for cols, pose in better:
            rows = torch.rand(len(x), generator=generator, dtype=torch.float64) < self.config.share
            x[rows.nonzero()[:, 0, None], cols[None, :]] = pose[cols][None, :]
            changed |= rows
        if getattr(score, "batch_relative", False):
            errors = score(x, None, ())      # errors relative to their batch do not compare: all, by shape
        else:
            errors = particles.errors.clone()
            errors[changed] = score(x[changed], None)
        return ParticleSet(x, errors, particles.log_w), len(better)
