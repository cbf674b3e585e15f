"""Silhouette rasteriser: numba kernel vs torch reference vs brute force vs ray casting."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from torchmocap.api import builtin_motion
from torchmocap.body.kinematics_fast import FastKinematics
from torchmocap.body.outer import OuterShape
from torchmocap.cameras.camera import Camera
from torchmocap.cameras.rigs import circle_rig, intrinsics, look_at
from torchmocap.errors import InputError
from torchmocap.observe.masks import ForegroundObservation, pack_rows, thick_residual, unpack_rows
from torchmocap.render.conics import posed_ellipsoids
from torchmocap.render.silhouette import SilhouetteRenderer

from conftest import random_reduced


@pytest.fixture(scope="module")
def ell(model):
    return OuterShape(model.tables).primitives(model.lengths)


@pytest.fixture(scope="module")
def rig():
    cams = circle_rig(3, size=(160, 120))
    cams[2] = Camera("small", intrinsics((128, 96), 55.0), np.zeros(5), cams[2].R, cams[2].t, (128, 96))
    return cams


def _kin(model, spaces, n, seed):
    x = random_reduced(spaces["tracking"], n, seed)
    x[:, :3] = torch.rand(n, 3, generator=torch.Generator().manual_seed(seed), dtype=x.dtype) - 0.5
    return model(spaces["tracking"].to_full(x))


def _renderers(cams, ell):
    return SilhouetteRenderer(cams, ell), SilhouetteRenderer(cams, ell, backend="torch")


def test_pack_roundtrip():
    m = np.random.default_rng(0).random((3, 7, 130)) < 0.5
    bits = pack_rows(m)
    assert bits.shape == (3, 7, 3) and bits.dtype == np.uint64
    assert np.array_equal(unpack_rows(bits, 130), m)
    assert int(sum(bin(int(w)).count("1") for w in bits.ravel())) == int(m.sum())


@pytest.mark.parametrize("source", ["random", "motion"])
def test_kernel_matches_reference_exactly(model, spaces, ell, rig, source):
    kin = _kin(model, spaces, 24, 1) if source == "random" else model(builtin_motion(model, 24))
    fast, ref = _renderers(rig, ell)
    m_fast, m_ref = fast.render(kin), ref.render(kin)
    assert m_fast.shape == (24, 3, 120, 160)
    assert int(m_fast.sum()) > 1000
    assert torch.equal(m_fast, m_ref)
    # foreground: one pose's silhouettes with holes punched in, and a blocking layer
    rng = np.random.default_rng(2)
    fg = [m_ref[3, c, :h, :w].numpy() & (rng.random((h, w)) > 0.1) for c, (w, h) in enumerate(fast.sizes)]
    block = [rng.random((h, w)) > 0.2 for (w, h) in fast.sizes]
    for b in (None, block):
        obs = fast.observe(fg, b)
        s_fast, s_ref = fast.score(kin, obs), ref.score(kin, obs)
        for a, r in zip((s_fast.error, s_fast.projected, s_fast.overlap),
                        (s_ref.error, s_ref.projected, s_ref.overlap)):
            assert torch.equal(a, r)


def test_error_is_bruteforce_xor_of_full_masks(model, spaces, ell, rig):
    kin = _kin(model, spaces, 8, 3)
    fast = SilhouetteRenderer(rig, ell)
    masks = fast.render(kin).numpy()
    rng = np.random.default_rng(4)
    fg = [rng.random((h, w)) < 0.3 for (w, h) in fast.sizes]
    block = [rng.random((h, w)) > 0.3 for (w, h) in fast.sizes]
    for b in (None, block):
        s = fast.score(kin, fast.observe(fg, b))
        for n in range(8):
            for c, (w, h) in enumerate(fast.sizes):
                B = np.ones((h, w), bool) if b is None else b[c]
                P, F = masks[n, c, :h, :w] & B, fg[c] & B
                assert int(s.error[n, c]) == int((P ^ F).sum())
                assert int(s.projected[n, c]) == int(P.sum())
                assert int(s.overlap[n, c]) == int((P & F).sum())
        assert torch.equal(s.total, s.error.sum(1))


def test_pixel_rule_matches_ray_casting(model, spaces, ell):
    """Independent geometry check: a pixel is drawn iff its ray meets an ellipsoid (up to
    pixels whose ray grazes a surface)."""
    cams = circle_rig(3, size=(96, 72))
    kin = _kin(model, spaces, 4, 5)
    masks = SilhouetteRenderer(cams, ell).render(kin).numpy()
    centres, axes = posed_ellipsoids(kin, ell)
    for c, cam in enumerate(cams):
        u, v = np.meshgrid(np.arange(96.0), np.arange(72.0))
        d = np.linalg.solve(cam.K, np.stack([u, v, np.ones_like(u)]).reshape(3, -1))   # (3, P)
        for n in range(4):
            hit = np.zeros(d.shape[1], bool)
            graze = np.zeros(d.shape[1], bool)
            for e in range(len(ell.names)):
                Ac = cam.R @ axes[n, e].numpy()
                cc = cam.R @ centres[n, e].numpy() + cam.t
                p = np.linalg.solve(Ac, d)
                q = np.linalg.solve(Ac, cc)
                disc = (p.T @ q) ** 2 - (p * p).sum(0) * (q @ q - 1)
                scale = (p * p).sum(0) * (q @ q)
                hit |= disc > 0
                graze |= np.abs(disc) < 1e-9 * scale
            diff = masks[n, c].reshape(-1) != hit
            assert hit.sum() > 100
            assert not (diff & ~graze).any()


def test_partial_render(model, spaces, ell, rig):
    kin = _kin(model, spaces, 6, 6)
    fast, ref = _renderers(rig, ell)
    all_parts = range(model.n_parts)
    assert torch.equal(fast.render(kin, parts=all_parts), fast.render(kin))
    arm = [model.tables.part_index(p) for p in ("OAL", "UAL", "HAL", "FIL")]
    legs = [model.tables.part_index(p) for p in ("OSL", "OSR", "USL", "USR", "FUL", "FUR")]
    m_arm, m_legs = fast.render(kin, parts=arm), fast.render(kin, parts=legs)
    assert torch.equal(m_arm, ref.render(kin, parts=arm))
    assert torch.equal(fast.render(kin, parts=arm + legs), m_arm | m_legs)
    assert int(m_arm.sum()) < int(fast.render(kin).sum())
    with pytest.raises(InputError, match="no outer ellipsoid"):
        fast.render(kin, parts=[model.tables.part_index("SBL")])
    # the kernel arrays of the last part set are reused by identity only for immutable sets: a
    # list changed in place, or another tuple, gets its own
    ta, tl, lst = tuple(arm), tuple(legs), list(arm)
    assert torch.equal(fast.render(kin, parts=ta), m_arm) and torch.equal(fast.render(kin, parts=ta), m_arm)
    assert torch.equal(fast.render(kin, parts=tl), m_legs)
    assert torch.equal(fast.render(kin, parts=lst), m_arm)
    lst[:] = legs
    assert torch.equal(fast.render(kin, parts=lst), m_legs)


def test_fused_pose_scoring_matches_separate_path(model, spaces, ell, rig):
    space = spaces["tracking"]
    template = builtin_motion(model, 10)[5]
    x = space.from_full(template[None]).repeat(200, 1)
    x += 0.05 * torch.randn(x.shape, generator=torch.Generator().manual_seed(7), dtype=x.dtype)
    fk = FastKinematics(model, space, template)
    fast = SilhouetteRenderer(rig, ell)
    ref = model(space.to_full(x[:1], template))
    obs = fast.observe([fast.render(ref)[0, c, :h, :w].numpy() for c, (w, h) in enumerate(fast.sizes)])
    fused = fast.score_poses(x, fk, obs)
    separate = fast.score(fk(x), obs)
    # the two paths run the same float32 FK code compiled in two places; pixels may differ
    # only where an edge passes within float32 rounding of a pixel centre
    diff = (fused.error - separate.error).abs()
    assert int(diff.max()) <= 2 and float(diff.float().mean()) < 0.05
    torch_path = SilhouetteRenderer(rig, ell, backend="torch").score_poses(x[:20], fk, obs)
    assert torch.equal(torch_path.error, separate.error[:20])


def test_degenerate_cases(model, ell):
    cam_size = (80, 60)
    R, t = look_at((0.0, -4.0, 1.0), (0.0, 0.0, 1.0))
    cam = Camera("c", intrinsics(cam_size, 60.0), np.zeros(5), R, t, cam_size)
    fast, ref = _renderers([cam], ell)
    pose = torch.zeros(4, model.full_dim, dtype=torch.float64)
    pose[:, 2] = 0.95          # pelvis height: the body stands on the floor
    pose[1, 1] = -8.0          # body behind the camera
    pose[2, 0] = 30.0          # far outside the image
    pose[3, 1] = -4.0          # camera inside the body: ellipsoids cross the near plane
    kin = model(pose)
    masks = fast.render(kin)
    assert torch.equal(masks, ref.render(kin))
    area = cam_size[0] * cam_size[1]
    assert int(masks[0].sum()) > 100 and int(masks[1:3].sum()) == 0
    assert int(masks[3].sum()) < int(masks[0].sum())
    empty = fast.observe([np.zeros((60, 80), bool)])
    full = fast.observe([np.ones((60, 80), bool)])
    P = masks.sum((1, 2, 3))
    assert torch.equal(fast.score(kin, empty).total, P)
    assert torch.equal(fast.score(kin, full).total, area - P)
    assert torch.equal(ref.score(kin, full).total, area - P)
    blocked = fast.observe([np.ones((60, 80), bool)], [np.zeros((60, 80), bool)])
    assert int(fast.score(kin, blocked).total.abs().sum()) == 0


def test_bad_input(model, ell):
    cam = circle_rig(1, size=(64, 48))[0]
    fast = SilhouetteRenderer([cam], ell)
    with pytest.raises(InputError, match="rows x 64 columns"):
        fast.observe([np.zeros((10, 10), bool)])
    with pytest.raises(InputError, match="1 cameras"):
        fast.observe([np.zeros((48, 64), bool)] * 2)
    distorted = Camera("d", cam.K, [0.1, 0, 0, 0, 0], cam.R, cam.t, cam.size)
    with pytest.raises(InputError, match="undistort"):
        SilhouetteRenderer([distorted], ell)
    with pytest.raises(InputError, match="backend"):
        SilhouetteRenderer([cam], ell, backend="opengl")
    other = SilhouetteRenderer(circle_rig(1, size=(32, 24)), ell)
    with pytest.raises(InputError, match="do not match"):
        fast.score(model(torch.zeros(1, model.full_dim)), other.observe([np.zeros((24, 32), bool)]))
    assert isinstance(ForegroundObservation.build([(4, 3)], [np.ones((3, 4))]).n_foreground[0], np.integer)


def test_thick_residual_ignores_outline_seams_and_finds_a_limb():
    """A fit one pixel off along the outline leaves only thin seams (0 after the opening); an
    arm the model lacks, or a model arm on background, leaves an arm-sized area; blocked
    pixels do not count; the worst camera is reported."""
    sizes = np.array([[80, 60], [80, 60]])
    fg = np.zeros((60, 80), bool)
    fg[10:50, 30:50] = True
    model = np.zeros_like(fg)
    model[11:51, 31:51] = True                                     # the torso one pixel off
    arm = fg.copy()
    arm[20:28, 50:75] = True                                       # an arm 8 px thick, 25 long
    assert thick_residual(ForegroundObservation.build(sizes, [fg, fg]), np.stack([model, model]), 5) == 0
    missed = thick_residual(ForegroundObservation.build(sizes, [fg, arm]), np.stack([model, model]), 5)
    assert 120 < missed <= 8 * 25
    stray = model.copy()
    stray[30:38, 5:30] = True                                      # the model's arm on background
    assert thick_residual(ForegroundObservation.build(sizes, [fg, fg]), np.stack([model, stray]), 5) > 120
    hidden = np.ones_like(fg)
    hidden[:, 52:] = False                                         # the arm behind an occluder
    assert thick_residual(ForegroundObservation.build(sizes, [fg, arm], [hidden, hidden]),
                          np.stack([model, model]), 5) == 0
    assert thick_residual(ForegroundObservation.build(sizes, [fg, arm]), np.stack([model, model]), 11) == 0
