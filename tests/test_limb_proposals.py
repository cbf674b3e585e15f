"""Limb proposals from the silhouettes (preset key ``proposals``, :mod:`torchmocap.track.limb_proposals`)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from torchmocap.cameras.camera import CameraRig
from torchmocap.errors import FormatError, InputError
from torchmocap.io.scene import read_scene
from torchmocap.sim.motion import Motion, builtin_motion
from torchmocap.sim.scene import SceneOptions, write_scene
from torchmocap.track.config import load_sampler
from torchmocap.track.limb_proposals import limb_of, point_scores
from torchmocap.track.tracker import FrameScore, Tracker


@pytest.fixture(scope="module")
def space(spaces):
    return spaces["tracking"]


@pytest.fixture(scope="module")
def cameras(tmp_path_factory, model):
    """The 3 circle cameras of a synthetic scene at 384x288."""
    root = tmp_path_factory.mktemp("scene") / "s"
    motion = Motion(builtin_motion(model, 2), model.lengths, 25.0, "built-in").restricted("tracking")
    write_scene(root, motion, SceneOptions(), sheet=False, progress=False)
    sc = read_scene(root)
    return sc.cameras, sc.poses[0]


def _preset(tmp_path, space, key: str):
    path = tmp_path / "p.yaml"
    path.write_text("partitions: {b: ['*'], up: ['OAL.rn', 'OAL.rb'], low: ['UAL.*'], spine: ['LS.*']}\n"
                    "presets:\n  one:\n    recover: {ratio: 1.3}\n"
                    f"    {key}\n    stages:\n      - {{params: [b], layers: 1, particles: 20}}\n")
    return load_sampler("one", space, path)


def test_the_default_proposes_all_four_limbs_and_bad_settings_are_named(tmp_path, model, space):
    cfg = load_sampler("bihs_robust", space).proposals
    names = [[tuple(space.names[i] for i in g) for g in limb] for limb in cfg.limbs]
    assert names[0] == [("SBL.rn", "SBL.rb", "OAL.rn", "OAL.rb"), ("OAL.rt", "UAL.rt", "UAL.rn")]
    assert names[2] == [("OSL.rn", "OSL.rb"), ("OSL.rt", "USL.rt", "USL.rn", "FUL.rb")]
    assert (cfg.draws, cfg.keep, cfg.lower_draws, cfg.render, cfg.share, cfg.evaluations) == (3000, 30, 150, 64, 0.3, 256)
    assert load_sampler("bihs", space).proposals is None
    assert "limb proposals" in load_sampler("bihs_robust", space).summary()
    csd = load_sampler("bihs_csd", space).summary()
    assert "3000 upper (each ranked with the best of 8 lower draws) x 30 kept" in csd and "up to 5 % worse" in csd
    assert "best of" not in load_sampler("bihs_robust", space).summary()
    parts = list(model.tables.part_names)
    arm = limb_of(model, space, *cfg.limbs[0])
    assert [parts[j] for j in arm.chain] == ["OAL", "UAL", "HAL", "FIL"]
    assert [parts[j] for j in arm.path] == ["SBL", "OAL", "UAL", "HAL", "FIL"]
    assert not {"SBL", "OAL", "UAL", "HAL", "FIL"} & {parts[j] for j in arm.rest} and len(arm.rest) == 23
    leg = limb_of(model, space, *cfg.limbs[3])
    assert [parts[j] for j in leg.chain] == ["OSR", "USR", "FUR", "FBR"] and len(leg.rest) == 24
    with pytest.raises(InputError, match="not a rotation of a body part"):
        limb_of(model, space, (space.names.index("LS.qt"),), cfg.limbs[0][1])
    with pytest.raises(InputError, match="not below"):
        limb_of(model, space, cfg.limbs[0][0], cfg.limbs[2][1])
    got = _preset(tmp_path, space, "proposals: {limbs: [[up, low]], draws: 100, keep: 10, lower_draws: 5, "
                                   "render: 8, share: 0.5, probes: 4, tolerance: 0.02, separate: true}").proposals
    assert (got.draws, got.keep, got.lower_draws, got.render, got.share, got.probes, got.tolerance, got.separate) == \
        (100, 10, 5, 8, 0.5, 4, 0.02, True)
    for key, msg in [("proposals: {limbs: [[up, arms]]}", r"proposals\.limbs\[0\].*unknown partition"),
                     ("proposals: {limbs: [up, low]}", r"proposals\.limbs.*\[upper, lower\]"),
                     ("proposals: {limbs: [[up, up]]}", r"proposals\.limbs\[0\].*share parameters"),
                     ("proposals: {limbs: [[up, low]], draws: 0}", r"proposals\.draws.*positive integer"),
                     ("proposals: {limbs: [[up, low]], draws: 5, keep: 10}", r"proposals\.keep.*exceed"),
                     ("proposals: {limbs: [[up, low]], keep: 2, lower_draws: 3}", r"proposals\.render.*exceed"),
                     ("proposals: {limbs: [[up, low]], share: 0}", r"proposals\.share.*\(0, 1\]"),
                     ("proposals: {limbs: [[up, low]], probes: -1}", r"proposals\.probes.*>= 0"),
                     ("proposals: {limbs: [[up, low]], tolerance: -0.1}", r"proposals\.tolerance.*>= 0"),
                     ("proposals: {limbs: [[up, low]], separate: 1}", r"proposals\.separate.*true or false"),
                     ("proposals: {limbs: [[up, low]], tries: 3}", r"proposals.*mapping with the key limbs")]:
        with pytest.raises(FormatError, match=msg):
            _preset(tmp_path, space, key)
    path = tmp_path / "q.yaml"
    path.write_text("partitions: {b: ['*'], up: ['OAL.rn'], low: ['UAL.*']}\npresets:\n  one:\n"
                    "    proposals: {limbs: [[up, low]]}\n    stages:\n      - {params: [b], layers: 1, particles: 20}\n")
    with pytest.raises(FormatError, match=r"proposals.*need recover"):
        load_sampler("one", space, path)


def test_point_scores_match_projecting_each_point_with_opencv(cameras):
    """The map value at the nearest pixel of each point's projection, summed over cameras and
    points; points outside the image add nothing."""
    cams = cameras[0]
    rig = CameraRig(cams)
    g = torch.Generator().manual_seed(0)
    W, H = cams[0].size
    maps = torch.randint(0, 3, (len(cams), H, W), generator=g, dtype=torch.int8)
    points = torch.rand(7, 5, 3, generator=g, dtype=torch.float64) * torch.tensor([4.0, 4.0, 2.0]) - torch.tensor([2.0, 2.0, 0])
    want = np.zeros(7)
    for c, cam in enumerate(cams):
        uv = cv2.projectPoints(points.reshape(-1, 3).numpy(), cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(7, 5, 2)
        for n in range(7):
            for p in range(5):
                u, v = (int(np.floor(a + 0.5)) for a in uv[n, p])
                if 0 <= u < W and 0 <= v < H:
                    want[n] += int(maps[c, v, u])
    assert np.array_equal(point_scores(rig, maps, points).numpy(), want)
    assert (want > 0).any()


def test_fused_point_scores_equal_the_whole_body_fk_and_torch_projection(model, space, cameras):
    """:class:`ChainScorer` (the chain posed again from the estimate's frames, projected and
    looked up in one numba pass) gives the scores of :func:`point_scores` of
    :func:`axis_points` of the whole body's FK, exactly, for every limb, the upper and the
    lower points, on cameras with lens distortion and with points outside some image.  (torch
    projects a batch with other float32 roundings than one pose: a point at a pixel's edge can
    land on either side; the kernel's result is that of one pose projected alone.)"""
    from dataclasses import replace as dc_replace
    from torchmocap.body.kinematics_fast import FastKinematics
    from torchmocap.track.limb_kernels import ChainScorer
    cams, template = cameras
    cams = [dc_replace(c, dist=np.array([0.08 * (-1) ** i, -0.02, 0.003, -0.002, 0.004, 0.01 * i, 0.0, 0.001]))
            for i, c in enumerate(cams)]
    cams[1] = dc_replace(cams[1], size=(150, 288))          # the body reaches out of this image
    rig = CameraRig(cams)
    fk = FastKinematics(model, space)
    scorer = ChainScorer(fk, rig)
    g = torch.Generator().manual_seed(4)
    maps = torch.randint(0, 3, (len(cams), 288, 384), generator=g, dtype=torch.int8)
    estimate = space.clamp(space.from_full(template[None]))[0]
    frames = fk(estimate[None])
    base = (frames.rotations[0].numpy(), frames.translations[0].numpy())
    lo, hi = space.lower, space.upper
    outside = 0
    for upper, lower in load_sampler("bihs_robust", space).proposals.limbs:
        limb = limb_of(model, space, upper, lower)
        cols = torch.tensor(upper + lower)
        x = estimate[None].repeat(2000, 1)
        x[:, cols] = lo[cols] + (hi[cols] - lo[cols]) * torch.rand(2000, len(cols), generator=g, dtype=torch.float64)
        j = fk(x).translations
        for low in (False, True):
            pts = limb.axis_points(j, low)
            want = point_scores(rig, maps, pts)
            got = scorer(x, base, limb.path, limb.points(low), maps)
            differ = (got != want).nonzero()[:, 0]
            assert len(differ) <= 2                     # torch's batched float32 projection rounds
            for k in differ.tolist():                   # a few in 10^4 differently; pose by pose, as
                assert got[k] == point_scores(rig, maps, pts[k:k + 1])[0]       # the kernel does
            assert want.std() > 0
        outside += int((rig.project(pts)[:, 1, :, 0] > 149.5).sum())
    assert outside > 100


def _lost_arm(model, space, cams, template):
    """A truth pose whose left arm stands away from the body, an estimate with that arm
    elsewhere (elbow >= 25 cm off), and the tracker of the default preset."""
    tr = Tracker(cams, model, space, load_sampler("bihs_robust", space), 25.0, template, seed=0)
    parts = list(model.tables.part_names)
    arm = [space.names.index(n) for n in ("SBL.rn", "SBL.rb", "OAL.rn", "OAL.rb", "OAL.rt", "UAL.rt", "UAL.rn")]
    chain = [parts.index(p) for p in ("UAL", "HAL", "FIL")]
    base = space.clamp(space.from_full(template[None]))[0]
    g = torch.Generator().manual_seed(3)
    lo, hi = space.lower[arm], space.upper[arm]

    def draw():
        x = base.clone()
        x[arm] = lo + (hi - lo) * torch.rand(len(arm), generator=g, dtype=torch.float64)
        return x

    chest = parts.index("BRK")
    while True:
        truth = draw()
        j = tr.fk(truth[None]).translations[0]
        if float((j[parts.index("HAL")] - j[chest]).norm()) > 0.45:
            break
    while True:
        lost = draw()
        if float((tr.fk(lost[None]).translations[0][chain[0]] - j[chain[0]]).norm()) > 0.25:
            break
    masks = tr.renderer.render(tr.fk(truth[None]))[0].numpy()
    fg = [masks[c, :h, :w] for c, (w, h) in enumerate(tr.renderer.sizes)]
    return tr, truth, lost, fg, chain


def _second_search_from_lost(tr, lost, obs, chain, jt):
    """Put ``tr`` at the lost-arm estimate (50 copies of it as the set) and run the frame's
    second search (``Tracker._recover``); returns its flags, the kept e_s, the largest distance
    (m) of the arm's ``chain`` joints from the truth's ``jt`` and the frame's evaluations."""
    from torchmocap.track.particles import ParticleSet
    x = lost[None].repeat(50, 1)
    tr.particles, tr.last = ParticleSet(x, tr.score(x, obs), ParticleSet.uniform(x).log_w), lost.clone()
    err = int(tr.score(lost[None], obs)[0])
    score = FrameScore(tr, obs)
    flags, kept, _ = tr._recover(obs, int(obs.n_foreground.sum()), err, score, torch.Generator().manual_seed(1))
    off = float((tr.fk(tr.last[None]).translations[0][chain] - jt).norm(dim=-1).max())
    return flags, kept, off, score.evaluations


def test_a_lost_arm_is_found_in_the_silhouettes(model, space, cameras):
    """From an estimate whose left arm is elsewhere, the proposals of that arm rank a candidate
    near the true arm (every joint within 5 cm) among the rendered ones, it fits better than
    the estimate, and a share of the particles takes it; the other limbs, already right, find
    nothing better and stay."""
    tr, truth, lost, fg, chain = _lost_arm(model, space, *cameras)
    obs = tr.renderer.observe(fg)
    err = float(tr.score(lost[None], obs)[0])
    jt = tr.fk(truth[None]).translations[0][chain]
    cand = tr.proposer.candidates(tr.proposer.limbs[0], lost, obs, torch.Generator().manual_seed(0))
    off = (tr.fk(cand).translations[:, chain] - jt).norm(dim=-1).max(1).values
    assert len(cand) == 64 and float(off.min()) < 0.05
    from torchmocap.track.particles import ParticleSet
    start = ParticleSet.uniform(lost[None].repeat(400, 1))
    start = ParticleSet(start.x, tr.score(start.x, obs), start.log_w)
    score = FrameScore(tr, obs)
    out, moved = tr.proposer.inject(start, lost, err, obs, score, torch.Generator().manual_seed(0))
    changed = (out.x != lost).any(1)
    assert moved == 1 and score.evaluations == 4 * 64 + int(changed.sum())       # candidates, then the changed
    assert 0.2 < float(changed.double().mean()) < 0.4
    new = out.x[changed]
    assert torch.equal(out.errors[changed], tr.score(new, obs)) and bool((out.errors[changed] < err).all())
    assert torch.equal(out.errors[~changed], start.errors[~changed])

    class Relative(FrameScore):                 # errors relative to their batch, as with colour
        def __init__(self, *args):
            super().__init__(*args)
            self.batch_relative, self.calls = True, []

        def __call__(self, x, parts, params=None):
            self.calls.append((len(x), parts, params))
            return super().__call__(x, parts, params)

    rel = Relative(tr, obs)
    out2, _ = tr.proposer.inject(start, lost, err, obs, rel, torch.Generator().manual_seed(0))
    assert torch.equal(out2.x, out.x) and rel.calls == [(400, None, ())]       # all of them, by shape
    assert torch.equal(out2.errors, tr.score(out.x, obs))
    off = (tr.fk(new).translations[:, chain] - jt).norm(dim=-1).max(1).values
    assert float(off.max()) < 0.1
    arm = [space.names.index(n) for n in ("SBL.rn", "SBL.rb", "OAL.rn", "OAL.rb", "OAL.rt", "UAL.rt", "UAL.rn")]
    others = [i for i in range(space.dim) if i not in arm]
    assert torch.equal(out.x[:, others], lost[None, others].expand(400, -1))


def test_the_second_search_of_a_frame_with_a_lost_arm_starts_from_the_proposals(model, space, cameras):
    """In the tracker: the lost arm leaves a thick mismatch, the frame is searched again, the
    proposals seed that search (flag ``proposed``; 256 renders and the changed particles'
    more than the search without them) and the kept estimate has the arm back; without
    proposals the same search ends further from it."""
    tr, truth, lost, fg, chain = _lost_arm(model, space, *cameras)
    jt = tr.fk(truth[None]).translations[0][chain]
    obs = tr.renderer.observe(fg)
    results = {}
    for proposals in (True, False):
        if not proposals:
            tr.proposer = None
        results[proposals] = _second_search_from_lost(tr, lost, obs, chain, jt)
    (flags, kept, off, n), (flags0, kept0, off0, n0) = results[True], results[False]
    assert flags == ["retried", "proposed", "recovered"] and off < 0.05 and kept < kept0
    assert "proposed" not in flags0 and off0 > 0.05 and n0 + 256 < n < n0 + 256 + 50


def test_separate_proposals_are_searched_apart_from_the_set_without_them(model, space, cameras):
    """``separate``: the second search runs from the set without the candidates, then once more
    from the set in which the share of particles (here all) took them, and the better fitting
    estimate stays: the lost arm comes back, and the frame costs one search more than a
    search from the mixed set (the candidates' renders and the changed particles alike)."""
    from dataclasses import replace
    tr, truth, lost, fg, chain = _lost_arm(model, space, *cameras)
    jt = tr.fk(truth[None]).translations[0][chain]
    obs = tr.renderer.observe(fg)
    P = tr.proposer
    results = {}
    for mode in ("mixed", "separate", "none"):
        tr.proposer = None if mode == "none" else P
        P.config = replace(P.config, share=1.0, separate=mode == "separate")
        results[mode] = _second_search_from_lost(tr, lost, obs, chain, jt)
    flags, kept, off, n = results["separate"]
    assert flags == ["retried", "proposed", "recovered"] and off < 0.05 and kept < results["none"][1]
    search = results["none"][3]                       # one second search from 50 particles
    assert n == results["mixed"][3] + search == 2 * search + 256 + 50
    robust = load_sampler("bihs_robust", space)
    assert "searched apart from the set without them" in replace(
        robust, proposals=replace(P.config, separate=True)).summary()
    assert "searched apart" not in robust.summary()


def test_probes_rank_each_upper_draw_with_its_best_lower_draw_as_a_loop_over_draws_does(model, space, cameras):
    """``probes``: every upper draw is ranked by its own point score plus the best of P lower
    draws made for it, the best ``keep`` go on, and their best probes compete with their
    ``lower_draws`` among the candidates.  Checked against the same draws scored one pose at
    a time (the random numbers drawn in the same order: uppers, probes, lowers)."""
    from dataclasses import replace
    tr, truth, lost, fg, chain = _lost_arm(model, space, *cameras)
    P = tr.proposer
    P.config = cfg = replace(P.config, draws=40, keep=5, lower_draws=6, render=12, probes=3)
    obs = tr.renderer.observe(fg)
    limb = P.limbs[0]
    got = P.candidates(limb, lost, obs, torch.Generator().manual_seed(7))

    maps = P.maps(limb, lost, obs)
    lo, hi = space.lower, space.upper
    g = torch.Generator().manual_seed(7)

    def draws(n, cols):
        k = torch.tensor(cols)
        return [lo[k] + (hi[k] - lo[k]) * r for r in torch.rand(n, len(k), generator=g, dtype=torch.float64)]

    def posed(base, cols, values):
        x = base.clone()
        x[list(cols)] = values
        return x

    def upper_score(x):
        return float(point_scores(P.rig, maps, limb.axis_points(tr.fk(x[None]).translations, False))[0])

    def lower_score(x):
        return float(point_scores(P.rig, maps, limb.axis_points(tr.fk(x[None]).translations, True))[0])

    uppers = [posed(lost, limb.upper, v) for v in draws(cfg.draws, limb.upper)]
    probe_values = draws(cfg.draws * cfg.probes, limb.lower)
    ranked = []
    for i, x in enumerate(uppers):
        tries = [posed(x, limb.lower, v) for v in probe_values[i * cfg.probes:(i + 1) * cfg.probes]]
        scores = [lower_score(t) for t in tries]
        best = max(range(cfg.probes), key=lambda k: (scores[k], -k))       # the first of equals
        ranked.append((upper_score(x) + scores[best], upper_score(x), tries[best]))
    keep = sorted(range(cfg.draws), key=lambda i: -ranked[i][0])[:cfg.keep]     # stable: ties in draw order
    lower_values = draws(cfg.keep * cfg.lower_draws, limb.lower)
    pool = [(ranked[i][1] + lower_score(ranked[i][2]), ranked[i][2]) for i in keep]
    for n, i in enumerate(keep):
        for v in lower_values[n * cfg.lower_draws:(n + 1) * cfg.lower_draws]:
            x = posed(uppers[i], limb.lower, v)
            pool.append((ranked[i][1] + lower_score(x), x))
    order = sorted(range(len(pool)), key=lambda k: -pool[k][0])[:cfg.render]
    want = torch.stack([pool[k][1] for k in order])
    assert torch.equal(got, want)
    P.config = replace(cfg, probes=0)                 # without probes: the upper draws alone rank
    assert not torch.equal(P.candidates(limb, lost, obs, torch.Generator().manual_seed(7)), got)


def test_a_tolerance_takes_candidates_that_fit_up_to_that_share_worse_than_the_estimate(model, space, cameras):
    """``tolerance`` t: a limb's best candidate is copied where its shape error is below
    (1 + t) times the estimate's; with t = 0 only where it fits better."""
    from dataclasses import replace
    from torchmocap.track.particles import ParticleSet
    tr, truth, lost, fg, chain = _lost_arm(model, space, *cameras)
    obs = tr.renderer.observe(fg)
    P = tr.proposer
    cand = P.candidates(P.limbs[0], lost, obs, torch.Generator().manual_seed(0))
    best = float(tr.renderer.score_poses(cand, tr.fk, obs).total.min())
    start = ParticleSet.uniform(lost[None].repeat(40, 1))
    start = ParticleSet(start.x, tr.score(start.x, obs), start.log_w)
    moved = {}
    for t in (0.0, 0.05):
        P.config = replace(P.config, tolerance=t)
        moved[t] = P.inject(start, lost, best / 1.03, obs, FrameScore(tr, obs), torch.Generator().manual_seed(0))[1]
    assert moved == {0.0: 0, 0.05: 1}
