"""Tracker: sampler presets, particle operations against obvious references, partial-render
sets, tracking accuracy on the built-in scene, resume = uninterrupted, bad input."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from conftest import interrupted_run
from torchmocap.body import BodyModel, PoseSpace, load_dof_set
from torchmocap.errors import FormatError, InputError
from torchmocap.io.masks import open_dataset
from torchmocap.io.scene import read_scene
from torchmocap.sim.motion import Motion, builtin_motion
from torchmocap.sim.scene import SceneOptions, write_scene
from torchmocap.observe.weights import WeightFunction
from torchmocap.track import layer_kernels
from torchmocap.track.config import AnnealStage, BranchStage, available_presets, load_sampler
from torchmocap.track.particles import ParticleSet, gaussian_noise, systematic_resample, weighted_covariance
from torchmocap.track.run import TrackOptions, track, track_people
from torchmocap.track.sampler import RenderSets
from torchmocap.track.tracker import Tracker, locate_subject


@pytest.fixture(scope="module")
def model():
    return BodyModel()


@pytest.fixture(scope="module")
def space(model):
    return PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))


@pytest.fixture(scope="module")
def scene(tmp_path_factory, model):
    """12 frames of the built-in motion restricted to the tracking set, 3 cameras, 192x144."""
    root = tmp_path_factory.mktemp("scene") / "s"
    motion = Motion(builtin_motion(model, 12), model.lengths, 25.0, "built-in").restricted("tracking")
    write_scene(root, motion, SceneOptions(size=(192, 144)), sheet=False, progress=False)
    return root


@pytest.mark.parametrize("dof_set", ["tracking", "tracking_upright", "full"])
def test_every_preset_resolves_and_covers_the_state(model, dof_set):
    space = PoseSpace(model.tables, load_dof_set(model.tables, dof_set))
    for name in available_presets():
        cfg = load_sampler(name, space)
        assert cfg.evaluations > 0
        covered = set()
        for s in cfg.stages:
            if isinstance(s, AnnealStage):
                covered |= set(s.estimates)
            else:
                assert len({frozenset(i for x in b for i in x.params) for b in s.branches}) == 1
                covered |= {i for x in s.branches[0] for i in x.params}
        assert covered == set(range(space.dim)), name


@pytest.mark.parametrize("name", ["bihs", "bihs_thesis"])
def test_bihs_matches_the_thesis_setting(space, name):
    cfg = load_sampler(name, space)
    first = cfg.stages[0]
    assert (first.layers, first.particles) == (10, 800)
    names = {space.names[i].split(".")[0] for i in first.params}
    limbs = [x for st in cfg.stages[1:] for b in st.branches for x in b]
    if name == "bihs_thesis":
        assert len(first.params) == space.dim
        assert all(x.std == 1.0 and x.particles == max(20, -(-20 * len(x.params) // 5)) for x in limbs)
        assert cfg.estimate == "best"
    else:        # ours: no shanks or forearms in the first APF; limbs 2x eq 4.40, starting at 1.5 sigma
        assert not names & {"USL", "USR", "UAL", "UAR"} and {"OSL", "OAL", "HS", "BEC"} <= names
        assert all(x.std == 1.5 and x.particles == max(20, -(-40 * len(x.params) // 5)) for x in limbs)
        assert cfg.estimate == "mean"
    assert {space.names[i].split(".")[0] for i in first.estimates} == {"BEC", "LS", "US"}
    assert [len(s.branches) for s in cfg.stages[1:]] == [5, 5]
    assert 9_000 <= cfg.evaluations <= 13_000        # ~10^4 evaluations per frame
    assert isinstance(cfg.stages[1], BranchStage)


def test_bad_presets_name_file_and_field(tmp_path, space):
    p = tmp_path / "s.yaml"
    p.write_text("partitions: {a: ['BEC.*']}\npresets:\n  x:\n    stages:\n      - {params: [nope], layers: 2}\n")
    with pytest.raises(FormatError, match=r"presets\.x\.stages\[0\]\.params.*unknown partition 'nope'"):
        load_sampler("x", space, p)
    p.write_text("partitions: {a: ['BEC.*']}\npresets:\n  x:\n    stages:\n      - {params: [a], layers: 2}\n")
    with pytest.raises(FormatError, match="no stage estimates"):
        load_sampler("x", space, p)
    with pytest.raises(InputError, match="unknown sampler preset"):
        load_sampler("nope", space)


def test_auto_counts_and_stage_std(tmp_path, space):
    p = tmp_path / "s.yaml"
    p.write_text("partitions: {a: ['BEC.*'], b: ['*']}\npresets:\n  x:\n    stages:\n"
                 "      - {params: [a], layers: auto, particles: auto x2, std: 0.5}\n"
                 "      - {params: [b], layers: 3, particles: 50}\n")
    first = load_sampler("x", space, p).stages[0]
    assert (first.layers, first.particles, first.std) == (4, 240, 0.5)     # d = 6: floor(2 sqrt 6), 2 x 20 x 6
    p.write_text("partitions: {b: ['*']}\npresets:\n  x:\n    stages:\n      - {params: [b], particles: autox}\n")
    with pytest.raises(FormatError, match="particles must be"):
        load_sampler("x", space, p)


def test_systematic_resampling_follows_the_weights():
    g = torch.Generator().manual_seed(1)
    w = torch.tensor([0.5, 0.25, 0.125, 0.125], dtype=torch.float64)
    idx = systematic_resample(w.log(), 800, g)
    counts = torch.bincount(idx, minlength=4).double()
    # systematic resampling is exact up to one particle per bin
    assert torch.all((counts - 800 * w).abs() <= 1)


def test_weighted_covariance_matches_numpy():
    g = torch.Generator().manual_seed(2)
    x = torch.randn(50, 4, generator=g, dtype=torch.float64)
    w = torch.rand(50, generator=g, dtype=torch.float64)
    ref = np.cov(x.numpy().T, aweights=w.numpy(), bias=True)
    assert np.allclose(weighted_covariance(x, (w / w.sum()).log()).numpy(), ref)


def test_weighted_covariance_unwraps_pelvis_rotations():
    """A set straddling +-pi in a wrapped dimension has the spread of its wrapped offsets, not
    of its raw values (which would be about pi wide)."""
    g = torch.Generator().manual_seed(5)
    x = torch.randn(400, 2, generator=g, dtype=torch.float64) * 0.05
    x[:, 0] += torch.pi                                   # around +-pi ...
    x[:, 0] = torch.remainder(x[:, 0] + torch.pi, 2 * torch.pi) - torch.pi   # ... stored wrapped
    log_w = torch.full((400,), -np.log(400.0), dtype=torch.float64)
    raw = weighted_covariance(x, log_w)
    cov = weighted_covariance(x, log_w, torch.tensor([True, False]))
    assert raw[0, 0] > 5.0                                # the naive variance
    assert abs(float(cov[0, 0]) - 0.05 ** 2) < 0.3 * 0.05 ** 2 and torch.allclose(cov[1, 1], raw[1, 1])


@pytest.mark.parametrize("mode", [1, 2])
def test_fused_diffusion_matches_the_torch_covariance_and_noise(space, mode):
    """layer_kernels.set_diffusion against weighted_covariance (pelvis heading straddling +-pi,
    some weights zero) and, for CSD, gaussian_noise's Cholesky factor on the same draws."""
    g = torch.Generator().manual_seed(6)
    n0, n = 80, 50
    x = space.clamp(torch.randn(n0, space.dim, generator=g, dtype=torch.float64) * 0.1)
    k = space.names.index("BEC.rt")
    x[:, k] = torch.remainder(torch.pi + 0.1 * torch.randn(n0, generator=g, dtype=torch.float64) + torch.pi,
                              2 * torch.pi) - torch.pi
    log_w = torch.log_softmax(torch.randn(n0, generator=g, dtype=torch.float64) * 2, 0)
    log_w[:5] = -torch.inf
    cols = torch.tensor(sorted({k, *torch.randperm(space.dim, generator=g)[:7].tolist()}))
    sig = torch.rand(len(cols), generator=g, dtype=torch.float64) * 0.1 + 0.01
    factor, floor = 0.6, 0.05
    cov = weighted_covariance(x[:, cols], log_w, space.is_pelvis_rotation[cols]) * factor + torch.diag((floor * sig) ** 2)
    assert cov[cols.tolist().index(k), cols.tolist().index(k)] < 0.1          # unwrapped
    z = torch.randn(n, len(cols), generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    noise, scale = np.empty((n, len(cols))), np.empty(len(cols))
    layer_kernels.set_diffusion(x.numpy(), log_w.numpy(), cols.numpy().astype(np.int64),
                                space.is_pelvis_rotation.numpy(), z.numpy(), sig.numpy(), factor, floor, mode,
                                noise, scale)
    if mode == 1:
        assert np.allclose(scale, cov.diagonal().sqrt().numpy(), rtol=1e-12) and np.array_equal(noise, z.numpy())
    else:
        ref = gaussian_noise(n, cov, torch.Generator().manual_seed(7))
        assert np.allclose(noise, ref.numpy(), rtol=0, atol=1e-12) and np.all(scale == 1.0)


def test_gaussian_noise_has_the_requested_covariance():
    g = torch.Generator().manual_seed(3)
    A = torch.randn(3, 3, generator=g, dtype=torch.float64)
    cov = A @ A.T
    cov[2] = cov[:, 2] = 0.0            # a parameter of sigma 0, which no particle moves
    z = gaussian_noise(200_000, cov, g)
    assert torch.allclose(z.T @ z / len(z), cov, atol=0.03 * float(cov.abs().max()))
    assert torch.equal(z[:, 2], torch.zeros(len(z), dtype=torch.float64))


@pytest.mark.parametrize("elitist", [True, False])
def test_layer_propagation_matches_the_torch_operations(space, elitist):
    """The fused numba layer (resample, diffuse, elitism, clamp) against systematic_resample,
    tensor arithmetic and PoseSpace.clamp, with poses pushed past the limits and pelvis
    rotations past +-pi."""
    g = torch.Generator().manual_seed(4)
    n0, n = 60, 45
    x_prev = space.clamp(torch.randn(n0, space.dim, generator=g, dtype=torch.float64))
    errors = torch.rand(n0, generator=g, dtype=torch.float64)
    log_w = torch.log_softmax(torch.randn(n0, generator=g, dtype=torch.float64) * 3, 0)
    k = space.names.index("BEC.rt")
    cols = torch.tensor(sorted({k, *torch.randperm(space.dim, generator=g)[:9].tolist()}))
    noise = torch.randn(n, len(cols), generator=g, dtype=torch.float64) * 4
    scale = torch.rand(len(cols), generator=g, dtype=torch.float64) + 0.5
    elite = int(torch.argmin(errors)) if elitist else -1
    # systematic_resample draws its one uniform offset from the generator: give the kernel the same
    u0 = float(torch.rand(1, generator=torch.Generator().manual_seed(9), dtype=torch.float64))
    ref = x_prev[systematic_resample(log_w, n, torch.Generator().manual_seed(9))]
    ref[:, cols] += noise * scale
    if elitist:
        ref[0] = x_prev[elite]
    ref = space.clamp(ref)

    out = np.empty((n, space.dim))
    layer_kernels.propagate(x_prev.numpy(), log_w.numpy(), u0, noise.numpy(), cols.numpy().astype(np.int64),
                            scale.numpy(), elite, space.lower.double().numpy(), space.upper.double().numpy(),
                            space.is_pelvis_rotation.numpy(), out)
    assert np.allclose(out, ref.numpy(), rtol=0, atol=1e-12)
    c = cols.tolist().index(k)
    assert bool(((noise[:, c] * scale[c]).abs() > torch.pi).any())      # the wrap was exercised
    assert np.all((out[:, k] >= -np.pi) & (out[:, k] < np.pi))


@pytest.mark.parametrize("errors", [[5.0, 3.0, 9.0, 3.0, 7.5], [4.0, 4.0, 4.0], [1.0]])
def test_layer_weights_match_the_weight_function(errors):
    e = torch.tensor(errors, dtype=torch.float64)
    out = np.empty(len(e))
    assert layer_kernels.power_log_weights(e.numpy(), 8.0, out)
    ref = WeightFunction("power", beta=8.0)(e).numpy()
    assert np.array_equal(np.isinf(out), np.isinf(ref))
    fin = np.isfinite(ref)
    assert np.allclose(out[fin], ref[fin], rtol=0, atol=1e-12)
    assert not layer_kernels.power_log_weights(np.array([1.0, np.nan]), 8.0, out[:2])


def test_render_sets_follow_the_estimated_parameters(model, space):
    rs = RenderSets(space, model.parents.tolist())
    names = model.tables.part_names
    torso = frozenset(i for i, n in enumerate(space.names) if n.split(".")[0] in ("BEC", "LS", "US"))
    parts = {names[p] for p in rs(torso)}
    assert {"BEC", "ULW", "OBW"} <= parts
    assert not parts & {"OSL", "USL", "OAL", "KO"}
    thigh = frozenset(space.names.index(n) for n in ("OSL.rn", "OSL.rb"))
    parts = {names[p] for p in rs(torso | thigh)}
    assert "OSL" in parts and "USL" not in parts      # thigh drawn before its torsion is estimated
    assert rs(frozenset(range(space.dim))) is None    # everything estimated: the whole body


def test_mean_estimate_wraps_pelvis_rotation(space):
    x = torch.zeros(2, space.dim, dtype=torch.float64)
    k = space.names.index("BEC.rt")
    x[0, k], x[1, k] = torch.pi - 0.1, -torch.pi + 0.1
    s = ParticleSet(x, torch.tensor([0.0, 1.0], dtype=torch.float64), torch.tensor([0.5, 0.5]).log().double())
    m = s.mean(space.is_pelvis_rotation)
    assert abs(abs(float(m[k])) - torch.pi) < 1e-9          # not 0, the naive average


def test_swivel_jumps_resolve_and_refuse_bad_settings(tmp_path, space):
    cfg = load_sampler("bihs_swivel", space)
    assert load_sampler("bihs", space).stages == cfg.stages
    assert [(space.names[a], space.names[b]) for a, b in cfg.jump_pairs] == [
        ("OAL.rt", "UAL.rt"), ("OAR.rt", "UAR.rt"), ("OSL.rt", "USL.rt"), ("OSR.rt", "USR.rt")]
    assert (cfg.jump_fraction, round(cfg.jump_size, 4)) == (0.1, 1.5708)
    assert load_sampler("bihs", space).jump_pairs == load_sampler("bihs_thesis", space).jump_pairs == ()
    assert cfg.scaled(0.25).jump_pairs == cfg.jump_pairs          # informed frames jump too
    for jumps, msg in [("{pairs: [[UAL.rt, OAL.rt]], fraction: 1.5, size: 1}", r"jumps\.fraction.*\[0, 1\)"),
                       ("{pairs: [[OAL.rt, UAL.rt]], fraction: 0.1}", r"jumps\.size.*positive angle"),
                       ("{pairs: [OAL.rt, UAL.rt], fraction: 0.1, size: 1}", r"jumps\.pairs.*\[upper, lower\]"),
                       ("{pairs: [[OAL.rt, UAL.tr]], fraction: 0.1, size: 1}", r"jumps\.pairs.*unknown.*UAL\.tr"),
                       ("{share: 0.1}", r"jumps.*mapping with the keys")]:
        with pytest.raises(FormatError, match=msg):
            _one_stage_preset(tmp_path, space, "jumps: " + jumps)


def _one_stage_preset(tmp_path, space, key: str):
    """Preset ``x`` of a presets file with the preset key ``key`` ("name: value") and one stage."""
    p = tmp_path / "s.yaml"
    p.write_text("partitions: {b: ['*']}\npresets:\n  x:\n    " + key + "\n    stages:\n      - {params: [b], layers: 2}\n")
    return load_sampler("x", space, p)


def test_a_swivel_jump_keeps_a_straight_limb_and_its_hand(model, space):
    """The pairs turn an upper limb's torsion by +a and the lower limb's by -a: with the limb
    straight (the null pose) no part origin moves and the hand or foot keeps its orientation,
    so the jump only changes the plane in which the elbow or knee will bend."""
    cfg = load_sampler("bihs_swivel", space)
    names, parents = list(model.tables.part_names), model.parents.tolist()
    x = space.from_full(torch.zeros(1, model.full_dim, dtype=torch.float64))[0]
    k0 = model(space.to_full(x[None], torch.zeros(model.full_dim, dtype=torch.float64)))
    for a, b in cfg.jump_pairs:
        lower = names.index(space.names[b].split(".")[0])               # forearm or shank
        below = [p for p in range(len(names)) if parents[p] == lower]  # hand or foot
        y = x.clone()
        y[a] += 0.5
        y[b] -= 0.5
        k = model(space.to_full(y[None], torch.zeros(model.full_dim, dtype=torch.float64)))
        assert below and torch.allclose(k.translations, k0.translations, atol=1e-9)
        assert torch.allclose(k.rotations[0, below], k0.rotations[0, below], atol=1e-9), space.names[a]
        y[b] += 1.0                                                       # one-sided: the hand turns
        k = model(space.to_full(y[None], torch.zeros(model.full_dim, dtype=torch.float64)))
        assert not torch.allclose(k.rotations[0, below], k0.rotations[0, below], atol=1e-3)


def test_swivel_jumps_turn_one_pair_of_the_chosen_particles(space):
    """Sampler._jump against a plain loop over the same random draws: the chosen particles'
    noise moves by +a and -a (a = +-size, in units of the stage's first-layer stds) in exactly
    one of the stage's pairs; the others keep their noise; a stage without a pair draws nothing."""
    from dataclasses import replace

    from torchmocap.track.sampler import Sampler
    cfg = replace(load_sampler("bihs_swivel", space), jump_fraction=0.3)
    sampler = Sampler(cfg, space, BodyModel().parents.tolist(), space.sigma(25.0))
    stage = next(x for x in cfg.stages[2].branches[3] if x.label == "upper_arm_L+forearm_L")
    sig = (space.sigma(25.0).double()[list(stage.params)] * stage.std).numpy()
    pos = {i: j for j, i in enumerate(stage.params)}
    pairs = [(pos[a], pos[b]) for a, b in cfg.jump_pairs if a in pos and b in pos]
    assert len(pairs) == 1                        # OAL.rt with UAL.rt
    n, d = 4000, len(stage.params)
    noise = torch.randn(n, d, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    out = noise.clone()
    sampler._jump(out, stage, torch.Generator().manual_seed(2))
    g = torch.Generator().manual_seed(2)
    pick = torch.rand(n, generator=g, dtype=torch.float64) < 0.3
    which = torch.randint(len(pairs), (n,), generator=g)
    sign = torch.randint(2, (n,), generator=g)
    expected = noise.clone()
    for r in range(n):
        if pick[r]:
            up, low = pairs[int(which[r])]
            turn = (1.0 if sign[r] else -1.0) * cfg.jump_size
            expected[r, up] += turn / sig[up]
            expected[r, low] -= turn / sig[low]
    assert torch.allclose(out, expected, rtol=0, atol=1e-12)
    turned = (out - noise) * torch.from_numpy(sig)
    moved = turned.abs() > 1e-9
    assert abs(moved.any(1).float().mean() - 0.3) < 0.03
    assert torch.allclose(turned[moved.any(1)][:, pairs[0][0]], -turned[moved.any(1)][:, pairs[0][1]])
    assert torch.allclose(turned[moved].abs(), torch.full_like(turned[moved], cfg.jump_size))
    torso = cfg.stages[0]
    g = torch.Generator().manual_seed(3)
    z = torch.zeros(10, len(torso.params), dtype=torch.float64)
    sampler._jump(z, torso, g)
    assert not z.any() and torch.equal(torch.rand(1, generator=g),
                                       torch.rand(1, generator=torch.Generator().manual_seed(3)))
    sigma = space.sigma(25.0).clone()
    sigma[stage.params[pairs[0][1]]] = 0.0          # UAL.rt no longer moves: its pair never jumps
    still = Sampler(cfg, space, BodyModel().parents.tolist(), sigma)
    z = torch.zeros(n, d, dtype=torch.float64)
    still._jump(z, stage, torch.Generator().manual_seed(2))
    assert torch.isfinite(z).all() and not z.any()


def test_recovery_settings_resolve_and_bad_ones_are_named(tmp_path, space):
    assert load_sampler("bihs", space).recover_ratio == 0           # off unless a preset asks
    robust = load_sampler("bihs_robust", space)              # bihs + final pass + jumps + recovery
    bihs = load_sampler("bihs", space)
    assert robust.name == "bihs_robust" and robust.stages[:-1] == bihs.stages   # + a pass over the whole state
    polish = robust.stages[-1]
    assert (polish.params, polish.layers, polish.particles, polish.std) == (tuple(range(space.dim)), 3, 300, 0.3)
    assert robust.jump_pairs == load_sampler("bihs_swivel", space).jump_pairs
    assert (robust.recover_ratio, robust.recover_window, robust.recover_std) == (1.3, 50, 2.0)
    assert (robust.recover_residual, robust.recover_width, robust.recover_refine) == (40, 5, 0)
    from dataclasses import replace
    refine = load_sampler("bihs_refine", space)          # bihs_robust, refined after the second search
    assert replace(refine, name=robust.name, description=robust.description, recover_refine=0) == robust
    assert refine.recover_refine == 1 and "refined by up to 1 more run" in refine.summary()
    default = load_sampler(TrackOptions().preset, space)     # bihs_robust with covariance-scaled diffusion
    assert default.name == "bihs_csd" and default.diffusion == "covariance" and robust.diffusion == "constant"
    assert (default.proposals.probes, default.proposals.tolerance) == (8, 0.05)      # and probing proposals
    assert (default.proposals.share, default.proposals.separate) == (1.0, True)       # searched on their own
    assert (robust.proposals.probes, robust.proposals.tolerance) == (0, 0.0)
    assert replace(default, name=robust.name, description=robust.description, diffusion="constant",
                   proposals=robust.proposals, recover_spread=0.0, recover_refine=0) == robust
    assert default.recover_spread == 1.0 and robust.recover_spread == 0.0     # noisy masks: see the README
    assert default.recover_refine == 1 and "refined by up to 1 more run" in default.summary()
    assert replace(default.proposals, probes=0, tolerance=0.0, share=0.3, separate=False) == robust.proposals
    thorough = load_sampler("bihs_thorough", space)      # bihs_csd searching again above the median, unrefined,
    assert replace(thorough, name=default.name, description=default.description, recover_ratio=1.3,
                   recover_refine=1, proposals=default.proposals) == default
    assert thorough.proposals == replace(default.proposals, share=0.3, separate=False)   # one mixed search
    assert thorough.recover_ratio == 1.0
    for recover, msg in [("{ratio: 0.5}", r"recover\.ratio.*0 \(off\) or >= 1"),
                         ("{ratio: 1.5, window: 0}", r"recover\.window.*positive"),
                         ("{ratio: 1.5, std: -1}", r"recover\.std.*positive"),
                         ("{ratio: 1.5, attempts: 2}", r"recover.*mapping with the keys")]:
        with pytest.raises(FormatError, match=msg):
            _one_stage_preset(tmp_path, space, "recover: " + recover)
    for recover, msg in [("{residual: -1}", r"recover\.residual.*area in pixels"),
                         ("{residual: 2.5}", r"recover\.residual.*area in pixels"),
                         ("{residual: 40, width: 1}", r"recover\.width.*thickness"),
                         ("{residual: 40, refine: -1}", r"recover\.refine.*number of runs"),
                         ("{residual: 40, refine: 0.5}", r"recover\.refine.*number of runs"),
                         ("{residual: 40, spread: -1}", r"recover\.spread.*factor >= 0")]:
        with pytest.raises(FormatError, match=msg):
            _one_stage_preset(tmp_path, space, "recover: " + recover)
    cfg = _one_stage_preset(tmp_path, space, "recover: {ratio: 1.3, window: 20, std: 3}")
    assert (cfg.recover_ratio, cfg.recover_window, cfg.recover_std) == (1.3, 20, 3.0)
    assert (cfg.recover_residual, cfg.recover_width, cfg.recover_refine) == (0, 5, 0) and cfg.recovers
    assert "recovery" in cfg.summary()
    cfg = _one_stage_preset(tmp_path, space, "recover: {residual: 30, width: 7}")
    assert (cfg.recover_ratio, cfg.recover_residual, cfg.recover_width) == (0, 30, 7) and cfg.recovers
    assert cfg.recover_spread == 0 and "median" not in cfg.summary()
    spread = _one_stage_preset(tmp_path, space, "recover: {residual: 30, spread: 1.5}")
    assert spread.recover_spread == 1.5 and "plus 1.5x the excess of their median" in spread.summary()
    assert "7 px thick" in cfg.summary()
    assert not _one_stage_preset(tmp_path, space, "recover: {}").recovers


def test_the_default_doubles_the_spine_and_neck_sigma_and_bad_factors_are_named(tmp_path, scene, model, space):
    """bihs_robust's ``sigma: {spine: 2, neck: 2}``: the coupled spine and neck parameters of
    the tracking set (LS, US, HS) diffuse at twice the motion model's sigma in every sampler of
    the tracker (first search, second search, informed); every other parameter, and every
    preset without the key, keeps eq 4.19's sigma; factors of overlapping partitions multiply."""
    robust, bihs = load_sampler("bihs_robust", space), load_sampler("bihs", space)
    coupled = [i for i, n in enumerate(space.names) if n.split(".")[0] in ("LS", "US", "HS")]
    assert len(coupled) == 9 and robust.sigma_scale == tuple((i, 2.0) for i in coupled)
    assert bihs.sigma_scale == () and "sigma of 9 parameters times 2" in robust.summary()
    base = space.sigma(25.0).double()
    want = base.clone()
    want[coupled] *= 2
    assert torch.equal(robust.motion_sigma(base), want) and torch.equal(bihs.motion_sigma(base), base)
    sc = read_scene(scene)
    tr = Tracker(sc.cameras, model, space, robust, sc.fps, sc.poses[0])
    assert all(torch.equal(s.sigma, robust.motion_sigma(space.sigma(sc.fps)).double())
               for s in (tr.sampler, tr.retry, tr.samplers["informed"]))
    cfg = _one_stage_preset(tmp_path, space, "sigma: {b: 1.5}")
    assert torch.allclose(cfg.motion_sigma(base), 1.5 * base)
    for key, msg in [("sigma: {b: 0}", r"sigma\.b.*positive number"), ("sigma: {b: yes}", r"sigma\.b.*positive number"),
                     ("sigma: {arms: 2}", r"sigma\.arms.*unknown partition"), ("sigma: [b]", r"sigma.*mapping")]:
        with pytest.raises(FormatError, match=msg):
            _one_stage_preset(tmp_path, space, key)


def test_a_poorly_fitting_frame_is_searched_again_and_keeps_the_better_fit(scene, model, space):
    """With ``recover`` a frame whose estimate fits worse than ratio x the median relative
    shape error of the last frames runs the sampler again (twice the evaluations, flag
    ``retried``) from the set it ended with, at ``std`` x the diffusion; the frame keeps the
    better fitting estimate, so it never fits worse than the same frame without recovery (whose
    first search draws the same random numbers).  Below the threshold nothing changes."""
    from dataclasses import replace
    sc = read_scene(scene)
    base = load_sampler("bihs_fast", space).scaled(0.3)
    cfg = replace(base, recover_ratio=1.5, recover_window=10, recover_std=2.0)
    x0 = space.from_full(sc.poses[:1])[0]
    trackers = []
    for c in (base, cfg):
        tr = Tracker(sc.cameras, model, space, c, sc.fps, sc.poses[0], seed=0)
        tr.start(x0)
        for t in range(5):
            tr.track(t, sc.foreground(t))
        trackers.append(tr)
    plain, rec = trackers
    assert torch.equal(plain.last, rec.last)
    assert len(rec._recent) == 5 and plain.retry is None
    for t in (5, 6):
        rec._recent.extend([rec._recent[-1] / 100] * 10)    # the last frames fitted 100x better
        a, b = plain.track(t, sc.foreground(t)), rec.track(t, sc.foreground(t))
        assert "retried" in b.flags and b.evaluations == 2 * a.evaluations == 2 * base.evaluations
        assert b.shape_error <= a.shape_error
        assert ("recovered" in b.flags) == (b.shape_error < a.shape_error)
        assert ("recovered" in b.flags) or torch.equal(a.reduced, b.reduced)
        plain.particles, plain.last = rec.particles, rec.last          # go on from the same set
    from torchmocap.track.tracker import FrameScore
    obs = rec.renderer.observe(sc.foreground(8))
    e_s = int(rec.score(rec.last[None], obs)[0])
    err = e_s / int(obs.n_foreground.sum())
    for factor, retried in [(1.4, False), (1.6, True)]:
        rec._recent.clear()
        rec._recent.extend([err / factor] * 10)
        flags, kept, residual = rec._recover(obs, int(obs.n_foreground.sum()), e_s, FrameScore(rec, obs),
                                             torch.Generator().manual_seed(0))
        assert ("retried" in flags) == retried and residual is None, factor      # no residual test here
        assert kept == int(rec.score(rec.last[None], obs)[0]) and (kept < e_s) == ("recovered" in flags)


def test_a_frame_searched_again_is_refined_while_further_runs_fit_better(scene, model, space):
    """``recover.refine: n``: after the second search the sampler runs again from the better
    set, at most n times, each run kept only where it fits better (flag ``refined``) and the
    refinement stopped at the first that does not.  The second search draws the same random
    numbers as without refinement, so the frame never fits worse than it would without it; a
    poor frame costs 2 + (runs made) frames' evaluations."""
    from dataclasses import replace
    sc = read_scene(scene)
    base = load_sampler("bihs_fast", space).scaled(0.3)
    plain_cfg = replace(base, recover_ratio=1.5, recover_window=10, recover_std=2.0)
    x0 = space.from_full(sc.poses[:1])[0]
    plain, refining = (Tracker(sc.cameras, model, space, c, sc.fps, sc.poses[0], seed=0)
                       for c in (plain_cfg, replace(plain_cfg, recover_refine=2)))
    for tr in (plain, refining):
        tr.start(x0)
        for t in range(5):
            tr.track(t, sc.foreground(t))
    assert torch.equal(plain.last, refining.last)              # nothing was searched again yet
    seen = set()
    for t in (5, 6, 7):
        for tr in (plain, refining):
            tr._recent.extend([tr._recent[-1] / 100] * 10)     # the last frames fitted 100x better
        a, b = plain.track(t, sc.foreground(t)), refining.track(t, sc.foreground(t))
        assert "retried" in a.flags and "retried" in b.flags and "refined" not in a.flags
        assert b.shape_error <= a.shape_error
        runs = 2 if "refined" in b.flags else 1              # the first run that fails to improve ends it
        assert b.evaluations == a.evaluations + runs * base.evaluations
        assert ("refined" in b.flags) == (b.shape_error < a.shape_error)
        assert ("refined" in b.flags) or torch.equal(a.reduced, b.reduced)
        seen.add("refined" in b.flags)
        plain.particles, plain.last = refining.particles, refining.last      # go on from the same set
    assert True in seen                  # the refinement improved some frame


def _track_with_blob(tr, sc, times, blob_from):
    """Track ``times`` of scene ``sc`` with ``tr``; from frame ``blob_from`` on, camera 1 also sees
    a 240 px blob, 12 px thick, far from the body (a lost arm's size)."""
    out = []
    for t in times:
        fg = [m.copy() for m in sc.foreground(t)]
        if t >= blob_from:
            fg[1][5:17, 5:25] = True
        out.append(tr.track(t, fg))
    return out


def test_a_frame_that_leaves_a_limb_sized_mismatch_is_searched_again(scene, model, space):
    """``recover.residual``: a frame whose estimate leaves more than that many pixels of
    mismatch ``width`` px thick in some camera is searched again even where its relative error
    is ordinary (no ratio test here), from the first frame on; thin seams along the outline do
    not trigger it.  A blob of foreground the body does not cover (a lost arm's size) does."""
    from dataclasses import replace
    sc = read_scene(scene)
    base = load_sampler("bihs_fast", space).scaled(0.3)
    x0 = space.from_full(sc.poses[:1])[0]

    def run(residual, blob):
        tr = Tracker(sc.cameras, model, space, replace(base, recover_residual=residual, recover_width=5),
                     sc.fps, sc.poses[0], seed=0)
        tr.start(x0)
        return _track_with_blob(tr, sc, range(3), 0 if blob else 3)

    for residual, blob, retried in [(200, True, True), (1, False, False), (300, True, False)]:
        rows = run(residual, blob)
        assert all(("retried" in r.flags) == retried for r in rows), (residual, blob)
        assert all(r.evaluations == (2 if retried else 1) * base.evaluations for r in rows)


def test_the_residual_test_discounts_the_mismatch_every_frame_leaves(scene, model, space):
    """``recover.residual`` counts the mismatch above the smallest of the last frames' (a shadow
    or a ghost in every frame of real footage calls for no search): a blob present in every
    frame is searched again only until RECOVER_MIN_HISTORY frames are known, one that appears
    after clean frames is searched; ``restore`` brings the history back."""
    from dataclasses import replace
    from torchmocap.track.tracker import RECOVER_MIN_HISTORY
    sc = read_scene(scene)
    cfg = replace(load_sampler("bihs_fast", space).scaled(0.3), recover_residual=100, recover_width=5)
    x0 = space.from_full(sc.poses[:1])[0]

    def tracker():
        tr = Tracker(sc.cameras, model, space, cfg, sc.fps, sc.poses[0], seed=0)
        tr.start(x0)
        return tr

    always = tracker()
    rows = _track_with_blob(always, sc, range(RECOVER_MIN_HISTORY + 2), 0)
    assert [("retried" in r.flags) for r in rows] == [True] * RECOVER_MIN_HISTORY + [False, False]
    assert all(200 <= r.residual <= 300 for r in rows)
    rows = _track_with_blob(tracker(), sc, range(7), 5)
    assert [("retried" in r.flags) for r in rows] == [False] * 5 + [True, True]
    assert all(r.residual < 100 for r in rows[:5])
    for history, retried in [([240] * RECOVER_MIN_HISTORY, False), ([], True)]:
        again = tracker()
        again.restore(always.particles, always.last, residuals=history)
        assert ("retried" in _track_with_blob(again, sc, [RECOVER_MIN_HISTORY + 2], 0)[0].flags) == retried


def test_the_residual_test_allows_for_a_mismatch_that_varies_from_frame_to_frame(scene, model, space):
    """``recover.spread``: the threshold rises by that factor times the excess of the recent
    mismatches' median over their smallest (noisy masks, whose blobs come and go), so that a
    blob no larger than the usual ones is not searched again; where the median equals the
    smallest (clean masks mostly leave no mismatch) the spread changes nothing."""
    from dataclasses import replace
    from torchmocap.track.tracker import RECOVER_MIN_HISTORY
    sc = read_scene(scene)
    cfg = replace(load_sampler("bihs_fast", space).scaled(0.3), recover_residual=100, recover_width=5)
    x0 = space.from_full(sc.poses[:1])[0]
    varying = [0] * (RECOVER_MIN_HISTORY // 2) + [240] * (RECOVER_MIN_HISTORY // 2 + 1)   # median 240
    for spread, history, retried in [(0.0, varying, True), (1.0, varying, False), (0.5, varying, True),
                                     (1.0, [0] * RECOVER_MIN_HISTORY, True)]:
        tr = Tracker(sc.cameras, model, space, replace(cfg, recover_spread=spread), sc.fps, sc.poses[0], seed=0)
        tr.start(x0)
        tr.restore(tr.particles, x0, residuals=history)
        row = _track_with_blob(tr, sc, [0], 0)[0]            # the blob leaves 200-300 px
        assert 200 <= row.residual <= 300
        assert ("retried" in row.flags) == retried, (spread, history)


def test_subject_is_located_from_the_masks(scene):
    sc = read_scene(scene)
    p = locate_subject(sc.cameras, sc.foreground(0))
    pelvis = sc.joints[0, 0].numpy()
    assert np.linalg.norm(p[:2] - pelvis[:2]) < 0.15


def test_bihs_tracks_the_builtin_scene(scene, model, space):
    """Noise-free masks, the rendering body, started from the ground truth: the estimate stays
    on the body (a loose bound; the evaluation script measures the real accuracy)."""
    sc = read_scene(scene)
    tr = Tracker(sc.cameras, model, space, load_sampler("bihs_fast", space), sc.fps, sc.poses[0], seed=0)
    tr.start(space.from_full(sc.poses[:1])[0])
    errs = []
    for t in range(len(sc)):
        r = tr.track(t, sc.foreground(t))
        assert r.evaluations > 1000
        errs.append(float((model(r.pose[None]).translations[0] - sc.joints[t, :28]).norm(dim=-1).mean()))
    assert errs[0] < 0.005                 # frame 0 from the ground truth keeps it (elitism)
    assert np.mean(errs) < 0.04


@pytest.mark.parametrize("preset,dof", [("bihs", "tracking"), ("bihs_swivel", "tracking"), ("apf", "tracking"),
                                        ("apf_vsd", "tracking"), ("apf_csd", "tracking"), ("bihs_csd", "tracking"),
                                        ("apf_csd", "full")])
def test_fused_annealing_gives_the_layer_by_layer_sets(scene, model, spaces, preset, dof):
    """Stages without adaptive sample sets run all their layers in one numba call
    (layer_kernels.anneal_layers); the one-layer-at-a-time path (torch resampling arithmetic,
    weighted covariances and Cholesky factors around the scoring kernel) is its oracle: the
    same random numbers give the same particle sets and evaluation counts (with scaled diffusion
    the poses to rounding: the two paths sum the covariances in different orders).  The full
    d.o.f. set has parameters of sigma 0, which stay put; here they differ between the
    incoming particles, as after informed predictions."""
    from torchmocap.track.sampler import Sampler
    from torchmocap.track.tracker import FrameScore
    space = spaces[dof]
    sc = read_scene(scene)
    cfg = load_sampler(preset, space).scaled(0.25)
    tr = Tracker(sc.cameras, model, space, cfg, sc.fps, sc.poses[0], seed=0)
    obs = tr.renderer.observe(sc.foreground(3))
    start = space.from_full(sc.poses[2:3].double()).repeat(5, 1)
    still = tr.sampler.sigma == 0
    start[:, still] += 0.05 * torch.randn(5, int(still.sum()), generator=torch.Generator().manual_seed(1),
                                          dtype=torch.float64)
    start = ParticleSet.uniform(space.clamp(start))
    fused = FrameScore(tr, obs)
    layered = FrameScore(tr, obs)
    layered.fused_args = None                      # the sampler then runs layer by layer
    sampler = Sampler(cfg, space, model.parents.tolist(), tr.sampler.sigma)
    a = sampler.step(start, fused, torch.Generator().manual_seed(4))
    b = sampler.step(start, layered, torch.Generator().manual_seed(4))
    assert fused.evaluations == layered.evaluations == cfg.evaluations
    assert torch.equal(a.errors, b.errors) and torch.equal(a.log_w, b.log_w)
    if cfg.diffusion == "constant":
        assert torch.equal(a.x, b.x)
    else:
        assert torch.allclose(a.x, b.x, rtol=0, atol=1e-12)
    rows = {tuple(r) for r in start.x[:, still].tolist()}
    assert {tuple(r) for r in a.x[:, still].tolist()} <= rows         # sigma-0 parameters not diffused


def test_adaptive_sets_on_a_dof_set_with_parameters_of_sigma_0(scene, model, spaces):
    """Eqs 4.43-4.46 measure the set's spread in units of sigma over the parameters that move:
    the full d.o.f. set's parameters of sigma 0 (which made the eigenvalues undefined) are left
    out, and stay put."""
    from torchmocap.track.sampler import Sampler
    from torchmocap.track.tracker import FrameScore
    space = spaces["full"]
    sc = read_scene(scene)
    cfg = load_sampler("bihs_adaptive", space).scaled(0.25)
    tr = Tracker(sc.cameras, model, space, cfg, sc.fps, sc.poses[0], seed=0)
    start = ParticleSet.uniform(space.from_full(sc.poses[2:3].double()))
    still = tr.sampler.sigma == 0
    assert still.any()
    out = Sampler(cfg, space, model.parents.tolist(), tr.sampler.sigma).step(
        start, FrameScore(tr, tr.renderer.observe(sc.foreground(3))), torch.Generator().manual_seed(4))
    assert torch.isfinite(out.x).all()
    assert torch.equal(out.x[:, still], start.x[:1, still].expand(len(out), -1))


def test_resume_gives_the_uninterrupted_result(scene, tmp_path, monkeypatch):
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=8)
    full = track(scene, tmp_path / "full", opts, progress=False)
    assert full.frames == 8
    interrupted_run(monkeypatch, scene, tmp_path / "cut", opts, at_call=5)
    kept = (tmp_path / "cut" / "frames.jsonl").read_text().splitlines()
    assert len(kept) == 4
    assert json.loads((tmp_path / "cut" / "track.json").read_text())["complete"] is False
    with open(tmp_path / "cut" / "frames.jsonl", "a") as f:
        f.write('{"frame": 4, "pose": [0.1')            # a torn line from a crash mid-write
    res = track(scene, tmp_path / "cut", opts, resume=True, progress=False)
    assert res.resumed_from == 4 and res.frames == 8
    a = np.load(tmp_path / "full" / "poses.npz")["poses"]
    b = np.load(tmp_path / "cut" / "poses.npz")["poses"]
    assert np.array_equal(a, b)
    assert json.loads((tmp_path / "cut" / "track.json").read_text())["complete"] is True
    for f in ("poses.bvh", "poses.csv", "stats.csv", "errors.csv", "errors.png", "summary.json"):
        assert (tmp_path / "cut" / f).exists()


def test_resume_with_recovery_restores_the_fit_history(scene, tmp_path, monkeypatch):
    """The recovery test compares with the relative errors of the last frames; a resumed run
    reads them back from frames.jsonl and retries the same frames as an uninterrupted run."""
    from torchmocap.track.config import presets_path
    presets = tmp_path / "presets.yaml"
    presets.write_text(presets_path().read_text() + "  recovering:\n    recover: {ratio: 1.0, window: 3}\n"
                       "    stages: [*first, *legs, *arms]\n")
    opts = TrackOptions(preset="recovering", presets_file=str(presets), particles_scale=0.1, stop=9)
    full = track(scene, tmp_path / "full", opts, progress=False)
    rows = [json.loads(x) for x in (tmp_path / "full" / "frames.jsonl").read_text().splitlines()]
    retried = [r["frame"] for r in rows if "retried" in r["flags"]]
    assert full.retried == len(retried) and full.flagged == 0
    assert 3 in retried and len(retried) < 9     # the first frame after the cut is one, not every frame
    interrupted_run(monkeypatch, scene, tmp_path / "cut", opts, at_call=4)
    track(scene, tmp_path / "cut", opts, resume=True, progress=False)
    assert np.array_equal(np.load(tmp_path / "full" / "poses.npz")["poses"],
                          np.load(tmp_path / "cut" / "poses.npz")["poses"])


def test_resume_after_a_rough_start_skips_the_heading_search(scene, tmp_path, monkeypatch):
    opts = TrackOptions(init="default", preset="bihs_fast", particles_scale=0.3, stop=3)
    full = np.load(track(scene, tmp_path / "full", opts, progress=False).out / "poses.npz")["poses"]
    interrupted_run(monkeypatch, scene, tmp_path / "cut", opts, at_call=3)
    track(scene, tmp_path / "cut", opts, resume=True, progress=False)
    assert np.array_equal(full, np.load(tmp_path / "cut" / "poses.npz")["poses"])


def test_resume_refuses_other_settings(scene, tmp_path):
    track(scene, tmp_path / "r", TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=2), progress=False)
    with pytest.raises(InputError, match="other settings"):
        track(scene, tmp_path / "r", TrackOptions(preset="apf", stop=2), resume=True, progress=False)
    with pytest.raises(InputError, match="other settings"):
        track(scene, tmp_path / "r", TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=2, score_scale=0.5),
              resume=True, progress=False)


def test_resume_refuses_a_preset_edited_since(scene, tmp_path):
    """The run's options name the preset; its settings are what decide the poses, so a run of
    an edited preset is not continued as if nothing had changed."""
    from torchmocap.track.config import presets_path
    presets = tmp_path / "presets.yaml"
    base = presets_path().read_text() + "  mine:\n    stages: [*first, *legs, {params: all, layers: 2, particles: 50, std: STD}]\n"
    presets.write_text(base.replace("STD", "0.5"))
    opts = TrackOptions(preset="mine", presets_file=str(presets), particles_scale=0.2, stop=2)
    by_path = TrackOptions(preset="mine", presets_file=presets, particles_scale=0.2, stop=2)
    assert by_path == opts                      # a library caller's Path is recorded as the CLI's string
    track(scene, tmp_path / "r", by_path, progress=False)
    assert track(scene, tmp_path / "r", opts, resume=True, progress=False).resumed_from == 2
    meta = json.loads((tmp_path / "r" / "track.json").read_text())   # recorded before `sigma` existed
    del meta["sampler_settings"]["sigma_scale"]
    (tmp_path / "r" / "track.json").write_text(json.dumps(meta))
    assert track(scene, tmp_path / "r", opts, resume=True, progress=False).resumed_from == 2
    presets.write_text(base.replace("STD", "0.3"))
    with pytest.raises(InputError, match="preset was edited"):
        track(scene, tmp_path / "r", opts, resume=True, progress=False)


def test_resume_accepts_limb_proposals_recorded_before_probes(scene, tmp_path):
    """Runs of a preset with limb proposals recorded before ``probes``, ``tolerance``,
    ``separate`` and ``recover.spread`` existed resume (they ran with none of them); a run
    recorded with other probes does not."""
    opts = TrackOptions(preset="bihs_robust", particles_scale=0.1, stop=2)
    track(scene, tmp_path / "r", opts, progress=False)
    path = tmp_path / "r" / "track.json"
    meta = json.loads(path.read_text())
    assert meta["sampler_settings"]["proposals"]["probes"] == 0
    for key in ("probes", "tolerance", "separate"):
        del meta["sampler_settings"]["proposals"][key]
    del meta["sampler_settings"]["recover_spread"]
    path.write_text(json.dumps(meta))
    assert track(scene, tmp_path / "r", opts, resume=True, progress=False).resumed_from == 2
    meta["sampler_settings"]["proposals"]["probes"] = 8
    path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="preset was edited"):
        track(scene, tmp_path / "r", opts, resume=True, progress=False)


def test_resume_accepts_runs_of_older_versions(scene, tmp_path):
    """A run written before an option existed resumes: matching options do not matter to a run
    without a motion model, but do to one with a graph (older runs matched raw snippets)."""
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=3)
    track(scene, tmp_path / "r", TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=2), progress=False)
    meta = json.loads((tmp_path / "r" / "track.json").read_text())
    for k in ("match_features", "score_scale"):                # options newer than the run
        del meta["options"][k]
    del meta["sampler_settings"]                               # so are the recorded sampler settings
    meta["options"]["stop"] = 3
    meta["frames"] = [0, 3]
    (tmp_path / "r" / "track.json").write_text(json.dumps(meta))
    assert track(scene, tmp_path / "r", opts, resume=True, progress=False).resumed_from == 2
    from torchmocap.track.run import _effective
    old = {**opts.to_json(), "graph": "g.npz"}
    del old["match_features"]
    assert _effective(old) != _effective({**opts.to_json(), "graph": "g.npz"})
    assert _effective(old) == _effective({**opts.to_json(), "graph": "g.npz", "match_features": "snippet"})


def test_empty_foreground_holds_the_last_pose(scene, tmp_path):
    root = tmp_path / "s"
    shutil.copytree(scene, root)
    for cam in (root / "masks").iterdir():
        from torchmocap.io.scene import write_mask
        write_mask(cam / "000003.png", np.zeros((144, 192), bool))
    res = track(root, tmp_path / "out", TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=5),
                progress=False)
    rows = [json.loads(line) for line in (tmp_path / "out" / "frames.jsonl").read_text().splitlines()]
    assert rows[3]["flags"] == ["empty"] and rows[3]["evaluations"] == 0
    assert rows[3]["pose"] == rows[2]["pose"]
    assert res.flagged == 1


def test_blocking_layers_are_used_unless_switched_off(scene, tmp_path):
    """A blocking layer that covers a camera's whole image removes that camera from the shape
    error; --no-blocking (ignore_blocking) tracks the masks as they are."""
    root = tmp_path / "s"
    shutil.copytree(scene, root)
    from torchmocap.io.scene import write_mask
    for i, cam in enumerate(sorted((root / "masks").iterdir())):
        write_mask(root / "blocking" / f"{cam.name}.png", np.full((144, 192), i != 0, bool))
    meta = json.loads((root / "scene.json").read_text())
    meta["options"]["occluders"] = [{"centre": [0.0, 9.0, 0.5], "size": [0.1, 0.1, 0.1]}]   # as if occluded
    (root / "scene.json").write_text(json.dumps(meta))
    opts = dict(preset="bihs_fast", particles_scale=0.3, stop=3)
    track(root, tmp_path / "with", TrackOptions(**opts), progress=False)
    track(root, tmp_path / "without", TrackOptions(**opts, ignore_blocking=True), progress=False)
    w = [json.loads(line) for line in (tmp_path / "with" / "frames.jsonl").read_text().splitlines()]
    wo = [json.loads(line) for line in (tmp_path / "without" / "frames.jsonl").read_text().splitlines()]
    # the foreground counted is that of the unblocked cameras only
    assert all(a["foreground"] < b["foreground"] for a, b in zip(w, wo))
    assert json.loads((tmp_path / "without" / "track.json").read_text())["options"]["ignore_blocking"]


def test_initial_pose_outside_limits_is_refused(scene, tmp_path, model):
    from torchmocap.io.poses import PoseSequence, save_pose_sequence
    bad = torch.zeros(1, 87, dtype=torch.float64)
    k = 3 + 3 * model.tables.part_index("USL") + 1          # knee flexion far outside its range
    bad[0, k] = 3.0
    save_pose_sequence(tmp_path / "bad.npz", PoseSequence(bad, model.lengths, 25.0))
    with pytest.raises(InputError, match="USL.rn.*outside its limits"):
        track(scene, tmp_path / "o", TrackOptions(init=str(tmp_path / "bad.npz"), stop=1), progress=False)


def test_mask_folder_checks_cameras_and_frames(scene, tmp_path):
    root = tmp_path / "m"
    root.mkdir()
    shutil.copy(scene / "cameras.toml", root)
    shutil.copytree(scene / "masks", root / "masks")
    ds = open_dataset(root, fps=25)
    assert len(ds) == 12 and len(ds.cameras) == 3
    names = sorted(p.name for p in (root / "masks").iterdir())
    (root / "masks" / names[1] / "000005.png").unlink()
    with pytest.raises(FormatError, match="first missing: 000005.png"):
        open_dataset(root)
    shutil.rmtree(root / "masks" / names[1])
    with pytest.raises(FormatError, match="calibration has cameras"):
        open_dataset(root)
    with pytest.raises(InputError, match="needs a synthetic scene"):
        shutil.copytree(scene / "masks" / names[1], root / "masks" / names[1])
        track(root, tmp_path / "o", TrackOptions(stop=1), progress=False)


def test_default_initialisation_converges_to_the_subject(scene, tmp_path):
    """From a rough upright pose at the triangulated position (8 headings), the pelvis ends near
    the truth after the refined first frame."""
    res = track(scene, tmp_path / "o", TrackOptions(init="default", preset="bihs_fast", stop=2), progress=False)
    assert res.errors["max_of_means"] < 250
    poses = np.load(tmp_path / "o" / "poses.npz")["poses"]
    sc = read_scene(scene)
    assert np.linalg.norm(poses[1, :3] - sc.poses[1, :3].numpy()) < 0.15


def test_error_summary_counts_runs_of_lost_frames():
    from torchmocap.evaluate.metrics import summarise
    e = np.full((10, 3), 10.0)
    e[2:5, 1] = 150.0          # 3 bad frames
    e[7, 0] = 120.0            # 1 bad frame
    s = summarise(e)
    assert s.frac_max_le_100 == 0.6 and s.longest_run_over_100 == 3 and s.last_frame_max == 10.0
    assert abs(s.mean - e.mean()) < 1e-12 and s.max == 150.0


def test_converges_from_a_half_metre_pelvis_offset(scene, model, space):
    """The thesis reports convergence from 0.5 m pelvis offsets; so does ours (3 refinements
    of the first frame)."""
    sc = read_scene(scene)
    tr = Tracker(sc.cameras, model, space, load_sampler("bihs", space), sc.fps, sc.poses[0], seed=0)
    x0 = space.from_full(sc.poses[:1])[0].clone()
    x0[space.names.index("BEC.tx")] += 0.35
    x0[space.names.index("BEC.ty")] += 0.35                     # 0.49 m away
    tr.start(x0)
    r = tr.track(0, sc.foreground(0), refine=3)
    assert float((r.pose[:3] - sc.poses[0, :3]).norm()) < 0.05


def test_informed_tracking_learns_then_predicts(scene, tmp_path):
    """--learn grows a graph from uninformed frames; --graph then tracks the same motion mostly
    informed, with far fewer evaluations."""
    learn = track(scene, tmp_path / "learn", TrackOptions(learn=True), progress=False)
    assert set(learn.modes) <= {"uninformed", "informed", "still"}
    graph = tmp_path / "learn" / "motion_graph.npz"
    assert graph.exists()
    inf = track(scene, tmp_path / "inf", TrackOptions(graph=str(graph)), progress=False)
    assert inf.modes["informed"]["share"] > 0.5
    assert inf.modes["informed"]["evaluations_per_frame"] < 0.3 * learn.modes["uninformed"]["evaluations_per_frame"]
    assert inf.errors["mean"] < 40
    assert "mode" in (tmp_path / "inf" / "stats.csv").read_text().splitlines()[0]


def test_each_mode_scores_at_its_image_scale(scene, model, space):
    """score_scale / informed_scale: a mode's sampler scores against masks resized to the scaled
    cameras (a pixel is set where at least half its area is); a scale outside (0, 1] or one that
    leaves tiny images is refused."""
    from torchmocap.observe.masks import resize_masks
    m = np.zeros((4, 6), bool)
    m[0, 0] = m[0, 1] = True              # 2 of 4 pixels of block (0, 0)
    m[2, 2] = True                        # 1 of 4 of block (1, 1)
    m[2:4, 4:6] = True                    # all of block (1, 2)
    assert resize_masks([m], np.array([[3, 2]]))[0].tolist() == [[True, False, False], [False, False, True]]
    sc = read_scene(scene)
    sampler = load_sampler("bihs_fast", space)
    for bad in (0.0, 1.5, 0.02):
        with pytest.raises(InputError, match="scale"):
            Tracker(sc.cameras, model, space, sampler, sc.fps, sc.poses[0], informed_scale=bad)
    tr = Tracker(sc.cameras, model, space, sampler, sc.fps, sc.poses[0], informed_scale=0.5)
    half = tr.renderer_at(0.5)
    assert half.sizes.tolist() == [[96, 72]] * 3
    scored = []
    original = half.score_pose_args
    half.score_pose_args = lambda fk, obs, parts=None: scored.append(obs.bits_fb.shape) or original(fk, obs, parts)
    tr.start(space.from_full(sc.poses[:1])[0])
    tr.track(0, sc.foreground(0))
    assert not scored                                        # no predictor: every frame uninformed, full scale
    tr.scales["uninformed"] = 0.5                            # as track --low-variance sets it
    r = tr.track(1, sc.foreground(1))
    assert scored and all(s[1] == 72 for s in scored)
    assert r.evaluations == sampler.evaluations
    e = float((model(r.pose[None]).translations[0] - sc.joints[1, :28]).norm(dim=-1).mean())
    assert e < 0.03


def test_informed_runs_resume_exactly(model, tmp_path, monkeypatch):
    """--learn and --graph runs interrupted late resume to the uninterrupted poses and graph:
    the vertices added so far are replayed from graph_log.jsonl, the predictor's state comes
    back with the particles (64 frames: the 2 s insertion delay passes at frame 50)."""
    from torchmocap.motion.graph import load_graph
    motion = Motion(builtin_motion(model, 64), model.lengths, 25.0, "built-in").restricted("tracking")
    sc = write_scene(tmp_path / "s", motion, SceneOptions(size=(128, 96)), sheet=False, progress=False)
    learn = TrackOptions(preset="bihs_fast", particles_scale=0.3, learn=True)
    track(sc, tmp_path / "full", learn, progress=False)
    logged = (tmp_path / "full" / "graph_log.jsonl").read_text().splitlines()
    assert 5 < len(logged) <= 14 and json.loads(logged[0])["at"] >= 50
    interrupted_run(monkeypatch, sc, tmp_path / "cut", learn, at_call=58)
    with open(tmp_path / "cut" / "graph_log.jsonl", "a") as f:
        f.write('{"at": 57, "pending": {"fra')                  # torn by the crash
    track(sc, tmp_path / "cut", learn, resume=True, progress=False)
    for name in ("poses.npz", "motion_graph.npz"):
        a, b = np.load(tmp_path / "full" / name), np.load(tmp_path / "cut" / name)
        key = "poses" if name == "poses.npz" else "snippets"
        assert np.array_equal(a[key], b[key]), name
    assert len(load_graph(tmp_path / "cut" / "motion_graph.npz")) > 0
    informed = TrackOptions(preset="bihs_fast", particles_scale=0.3, graph=str(tmp_path / "full" / "motion_graph.npz"))
    track(sc, tmp_path / "inf", informed, progress=False)
    interrupted_run(monkeypatch, sc, tmp_path / "inf_cut", informed, at_call=40)
    track(sc, tmp_path / "inf_cut", informed, resume=True, progress=False)
    a, b = (np.load(tmp_path / d / "poses.npz")["poses"] for d in ("inf", "inf_cut"))
    assert np.array_equal(a, b)
    modes = [json.loads(line)["mode"] for line in (tmp_path / "inf" / "frames.jsonl").read_text().splitlines()]
    assert "informed" in modes[40:]


def test_neural_proposals_inform_frames_and_resume(scene, tmp_path, monkeypatch):
    """--proposal with --proposal-informs and no graph: every frame after the first two is
    informed by the next-pose model's candidates; an interrupted run resumes exactly."""
    from pathlib import Path
    ckpt = str(Path(__file__).resolve().parents[1] / "checkpoints" / "next_pose_cmu13.pt")
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=10, proposal=ckpt, proposal_informs=True)
    full = track(scene, tmp_path / "full", opts, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "full" / "frames.jsonl").read_text().splitlines()]
    assert rows[0]["mode"] == "uninformed" and all(r["mode"] == "informed" for r in rows[2:])
    assert full.errors["mean"] < 40
    interrupted_run(monkeypatch, scene, tmp_path / "cut", opts, at_call=6)
    track(scene, tmp_path / "cut", opts, resume=True, progress=False)
    a, b = (np.load(tmp_path / d / "poses.npz")["poses"] for d in ("full", "cut"))
    assert np.array_equal(a, b)


def test_track_either_person_of_a_two_person_scene(model, tmp_path):
    """--person picks whose ground truth initialises and scores the run; the other person is
    extra foreground (here: far enough away not to disturb)."""
    motion = Motion(builtin_motion(model, 8), model.lengths, 25.0, "built-in").restricted("tracking")
    poses = motion.poses.clone()
    poses[:, 0] += 1.2
    sc = write_scene(tmp_path / "s", motion, SceneOptions(size=(160, 120)), sheet=False, progress=False,
                     others=(Motion(poses, model.lengths, 25.0, "built-in, 1.2 m aside"),))
    opts = dict(preset="bihs_fast", particles_scale=0.3)
    r0 = track(sc, tmp_path / "p0", TrackOptions(**opts), progress=False)
    r1 = track(sc, tmp_path / "p1", TrackOptions(**opts, person=1), progress=False)
    p1 = np.load(tmp_path / "p1" / "poses.npz")["poses"]
    assert r0.errors["mean"] < 40 and r1.errors["mean"] < 40
    assert abs(p1[:, 0].mean() - poses[:, 0].mean().item()) < 0.05        # it tracked the second person
    with pytest.raises(InputError, match="person 2 does not exist"):
        track(sc, tmp_path / "p2", TrackOptions(**opts, person=2), progress=False)
    # person 0 again, the other person's track excluded: their silhouettes leave the foreground
    r0x = track(sc, tmp_path / "p0x", TrackOptions(**opts, exclude=(str(tmp_path / "p1"),)), progress=False)
    fg = [[json.loads(x)["foreground"] for x in (tmp_path / d / "frames.jsonl").read_text().splitlines()]
          for d in ("p0", "p0x")]
    assert all(b < a for a, b in zip(*fg)) and r0x.errors["mean"] < 40
    with pytest.raises(InputError, match="not a finished track"):
        track(sc, tmp_path / "p0y", TrackOptions(**opts, exclude=(str(tmp_path),)), progress=False)


def test_track_people_together_each_without_the_others_and_resume(model, tmp_path, monkeypatch):
    """--people: frame by frame, person 0 is tracked without person 1 at their last estimate
    (the initial pose at frame 0), then person 1 without person 0 at the new one, except where
    the person's own last estimate is in front of the other's (the z-buffers of
    render_parts, whole images); checked pixel for pixel against the scene's foreground.  An
    interrupted joint run resumes to the poses of an uninterrupted one, the person that lagged
    catching up first."""
    from torchmocap.body.outer import OuterShape
    from torchmocap.render.zbuffer import render_parts
    from torchmocap.track.silhouettes import BodySilhouettes
    motion = Motion(builtin_motion(model, 6), model.lengths, 25.0, "built-in").restricted("tracking")
    poses = motion.poses.clone()
    poses[:, 0] += 0.7
    sc = write_scene(tmp_path / "s", motion, SceneOptions(size=(160, 120)), sheet=False, progress=False,
                     others=(Motion(poses, model.lengths, 25.0, "built-in, 0.7 m aside"),))
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, people=(0, 1))
    res = track_people(sc, tmp_path / "full", opts, progress=False)
    assert set(res) == {0, 1} and all(r.frames == 6 and r.errors["mean"] < 60 for r in res.values())
    people = json.loads((tmp_path / "full" / "people.json").read_text())
    assert people["people"] == [0, 1] and people["runs"] == {"0": "person0", "1": "person1"}
    data = read_scene(sc)
    rows = {p: [json.loads(x) for x in (tmp_path / "full" / f"person{p}" / "frames.jsonl").read_text().splitlines()]
            for p in (0, 1)}
    bodies = {p: BodySilhouettes(BodyModel(lengths=data.person(p).tracking_lengths), data.person(p).tracking_scale,
                                 data.cameras, 2) for p in (0, 1)}

    def depth(p, pose):
        m = bodies[p].model
        return [z.depth for z in render_parts(m(pose.double()[None]), OuterShape(m.tables).primitives(
            m.lengths, data.person(p).tracking_scale), data.cameras)]

    def pose(p, t):
        return torch.tensor(rows[p][t]["pose"]) if t >= 0 else data.person(p).poses[0]
    in_front = 0
    for t in range(6):
        fg = data.foreground(t)
        seen = {0: (pose(0, t - 1), pose(1, t - 1)), 1: (pose(1, t - 1), pose(0, t))}     # (own, other's)
        for p in (0, 1):
            own, other = seen[p]
            zo, zq = depth(p, own), depth(1 - p, other)
            kept = 0
            for c, f in enumerate(fg):
                sil = bodies[1 - p].draw(other, c)
                front = sil & bodies[p].draw(own, c) & (zo[c] < zq[c])
                in_front += int(front.sum())
                kept += int((f & ~(sil & ~front)).sum())
            assert rows[p][t]["foreground"] == kept < sum(int(f.sum()) for f in fg)
    assert in_front > 0
    # Ctrl-C in person 1's third frame: person 0 has finished it, person 1 has not
    interrupted_run(monkeypatch, sc, tmp_path / "cut", opts, at_call=6, run=track_people)
    assert [len((tmp_path / "cut" / f"person{p}" / "frames.jsonl").read_text().splitlines()) for p in (0, 1)] == [3, 2]
    again = track_people(sc, tmp_path / "cut", opts, resume=True, progress=False)
    assert again[0].resumed_from == 3 and again[1].resumed_from == 2
    for p in (0, 1):
        a, b = (np.load(tmp_path / d / f"person{p}" / "poses.npz")["poses"] for d in ("full", "cut"))
        assert np.array_equal(a, b)
    for bad, match in (((0,), "two or more different people"), ((1, 1), "two or more different people"),
                       ((0, 2), "person 2 does not exist")):
        with pytest.raises(InputError, match=match):
            track_people(sc, tmp_path / "bad", TrackOptions(people=bad), progress=False)
    with pytest.raises(InputError, match="exclude each other"):
        track_people(sc, tmp_path / "bad", TrackOptions(people=(0, 1), person=1), progress=False)
    with pytest.raises(InputError, match="track_people"):
        track(sc, tmp_path / "bad", opts, progress=False)

