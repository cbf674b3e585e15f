import numpy as np
import pytest
import torch

from conftest import random_reduced
from torchmocap.body import load_dof_set
from torchmocap.body.outer import OuterShape, body_mesh, world_ellipsoids
from torchmocap.body.shape import ShapePCA, scaled_lengths, stature
from torchmocap.body.smoothing import smooth_poses
from torchmocap.errors import FormatError, InputError


def test_dof_set_sizes(spaces):
    assert {n: s.dim for n, s in spaces.items()} == {
        "full": 65, "coupled": 54, "tracking": 41, "tracking_upright": 38}


def test_unknown_dof_set(tables):
    with pytest.raises(InputError, match="unknown d.o.f. set 'nope'"):
        load_dof_set(tables, "nope")


def test_spine_coupling_equations(tables, spaces):
    sp = spaces["coupled"]
    x = random_reduced(sp, 5, seed=1)
    full = sp.to_full(x)
    for g, members in tables.spine_groups.items():
        for c, a in enumerate("tnb"):
            name = f"{g}.q{a}"
            if name not in sp.names:
                continue
            q = x[:, sp.names.index(name)]
            for j in members:   # eqs 3.22-3.28
                want = q * (tables.rmax[j, c] - tables.rmin[j, c]) + tables.rmin[j, c]
                assert torch.allclose(full[:, 3 + 3 * j + c], want)
    # q = 0.5 everywhere is the middle of every coupled joint range
    mid = sp.null().clone()
    for i, n in enumerate(sp.names):
        if ".q" in n:
            mid[i] = 0.5
    f = sp.to_full(mid[None])[0]
    ulw = tables.part_index("ULW")
    assert f[3 + 3 * ulw + 2] == pytest.approx((tables.rmin[ulw, 2] + tables.rmax[ulw, 2]) / 2)


@pytest.mark.parametrize("name", ["full", "coupled", "tracking", "tracking_upright"])
def test_reduced_full_round_trip(spaces, name):
    sp = spaces[name]
    x = random_reduced(sp, 50, seed=2)
    assert torch.allclose(sp.from_full(sp.to_full(x)), x, atol=1e-12)


def test_template_fills_inactive(spaces, tables):
    sp = spaces["tracking"]
    tpl = torch.randn(87, dtype=torch.float64)
    full = sp.to_full(sp.null()[None], template=tpl)
    fil = 3 + 3 * tables.part_index("FIL") + 1
    assert full[0, fil] == tpl[fil]


def test_clamp_respects_limits(spaces):
    sp = spaces["full"]
    x = random_reduced(sp, 200, seed=3) * 3.0
    c = sp.clamp(x)
    rot = ~torch.isinf(sp.lower)
    assert torch.all(c[:, rot] >= sp.lower[rot] - 1e-12) and torch.all(c[:, rot] <= sp.upper[rot] + 1e-12)
    sp.validate(c)
    pelvis = sp.names.index("BEC.rt")
    assert torch.allclose(torch.cos(c[:, pelvis]), torch.cos(x[:, pelvis]), atol=1e-9)
    with pytest.raises(InputError, match="outside its limits"):
        sp.validate(x)
    full = sp.to_full(x)
    fc = sp.clamp_full(full)
    assert torch.allclose(sp.clamp(sp.from_full(fc)), sp.from_full(fc), atol=1e-12)


def test_motion_sigma(spaces, tables):
    sp = spaces["full"]
    s25 = sp.sigma(25.0)
    uar = sp.names.index("UAR.rt")  # 945 deg/s / 25 = 37.8 deg -> capped at 12.5
    assert s25[uar] == pytest.approx(np.deg2rad(12.5))
    bec = sp.names.index("BEC.rn")  # 35 deg/s / 25 = 1.4 deg
    assert s25[bec] == pytest.approx(np.deg2rad(35.0 / 25.0))
    assert torch.all(sp.sigma(100.0) <= s25)
    cs = spaces["coupled"].sigma(25.0)
    assert torch.all(cs[[i for i, n in enumerate(spaces["coupled"].names) if ".q" in n]] > 0)
    with pytest.raises(InputError):
        sp.sigma(0)


def test_scaled_lengths_and_stature(tables):
    mean = torch.as_tensor(tables.mean_lengths)
    assert stature(tables, mean) == pytest.approx(1.7265, abs=1e-3)
    L = scaled_lengths(tables, height=1.60)
    assert stature(tables, L) == pytest.approx(1.60)
    with pytest.raises(InputError):
        scaled_lengths(tables, factor=-1.0)


def test_shape_pca_matches_equations():
    g = torch.Generator().manual_seed(0)
    basis = torch.randn(3, 43, generator=g, dtype=torch.float64)
    X = torch.randn(40, 3, generator=g, dtype=torch.float64) * torch.tensor([5.0, 2.0, 1.0]) @ basis + 1.0
    pca = ShapePCA(n_components=3).fit(X)
    Xc = X - X.mean(0)
    cov = Xc.T @ Xc / 39
    ev = torch.linalg.eigvalsh(cov).flip(0)[:3]
    assert torch.allclose(pca.explained_variance_, ev)
    assert torch.allclose(pca.inverse_transform(pca.transform(X)), X, atol=1e-9)
    assert pca.explained_variance_ratio_.sum() == pytest.approx(1.0)
    pca2 = ShapePCA(variance=0.5).fit(X)
    assert pca2.components_.shape[0] == 1


def test_outer_shape_and_mesh(model, tables, tmp_path):
    outer = OuterShape(tables)
    ell = outer.primitives(model.lengths)
    assert len(ell.names) == 24 and (ell.radii > 0).all()
    k = model(torch.zeros(1, 87, dtype=torch.float64))
    mesh = body_mesh(k, ell)
    height = mesh.vertices[:, 2].max() - mesh.vertices[:, 2].min()
    assert 1.70 < height < 1.82
    assert len(mesh.metadata["face_parts"]) == len(mesh.faces)
    for ext in ("obj", "ply", "glb"):
        mesh.export(tmp_path / f"body.{ext}")
        assert (tmp_path / f"body.{ext}").stat().st_size > 1000
    # the outer shape follows the skeleton: twice the lengths, twice the centres offsets
    ell2 = outer.primitives(model.lengths * 2)
    thigh = ell.names.index("thigh_L")
    assert torch.allclose(ell2.centres[thigh], 2 * ell.centres[thigh])
    c, A = world_ellipsoids(k, ell.subset([tables.part_index("KO")]))
    assert c.shape == (1, 1, 3) and A.shape == (1, 1, 3, 3)


def test_outer_shape_bad_config(tables, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("ellipsoids:\n  - {name: x, part: NOPE, centre: ['0','0','0'], radii: ['1','1','1']}\n")
    with pytest.raises(FormatError, match="bad.yaml.*NOPE"):
        OuterShape(tables, p)
    p.write_text("ellipsoids:\n  - {name: x, part: KO, centre: ['0','0','l99'], radii: ['1','1','1']}\n")
    with pytest.raises(FormatError, match="unknown length name 'l99'"):
        OuterShape(tables, p)


def test_smoothing_constant_sequence_unchanged(model, spaces):
    sp = spaces["full"]
    x = random_reduced(sp, 1, seed=4)
    poses = sp.to_full(x).expand(12, -1).clone()
    sm = smooth_poses(model, poses)
    assert (model(sm).joints - model(poses).joints).abs().max() < 1e-9
    assert torch.allclose(sm, poses, atol=1e-9)


def test_smoothing_reduces_jitter(model, spaces):
    sp = spaces["tracking"]
    T = 60
    a = random_reduced(sp, 1, seed=5)
    b = random_reduced(sp, 1, seed=6)
    s = torch.linspace(0, 1, T, dtype=torch.float64)[:, None]
    clean = sp.to_full(sp.clamp(a + (b - a) * s * 0.3))
    g = torch.Generator().manual_seed(1)
    noisy = clean + torch.randn(clean.shape, generator=g, dtype=torch.float64) * 0.03
    sm = smooth_poses(model, noisy, window=5)
    jc, jn, js = (model(p).joints for p in (clean, noisy, sm))
    err_noisy = (jn - jc).norm(dim=-1).mean()
    err_smooth = (js - jc).norm(dim=-1).mean()
    accel = lambda j: (j[2:] - 2 * j[1:-1] + j[:-2]).norm(dim=-1).mean()
    assert err_smooth < 0.8 * err_noisy
    assert accel(js) < 0.5 * accel(jn)


def test_smoothing_keeps_deep_knee_flexion(model, tables, spaces):
    poses = torch.zeros(7, 87, dtype=torch.float64)
    k = 3 + 3 * tables.part_index("USL") + 1
    poses[:, k] = torch.linspace(2.3, 2.5, 7, dtype=torch.float64)  # > 90 deg
    sm = smooth_poses(model, poses)
    # interior frames: a symmetric window around a linear ramp about one axis is exact
    assert torch.allclose(sm[2:-2, k], poses[2:-2, k], atol=1e-6)
    # ends: the cut window is one-sided and lags by less than a frame's step
    assert torch.allclose(sm[:, k], poses[:, k], atol=0.034)


def test_shape_pca_save_load_and_sample(tmp_path):
    g = torch.Generator().manual_seed(3)
    X = torch.randn(30, 43, generator=g, dtype=torch.float64)
    pca = ShapePCA(n_components=4).fit(X)
    pca.save(tmp_path / "pca.npz")
    back = ShapePCA.load(tmp_path / "pca.npz")
    assert torch.allclose(back.transform(X), pca.transform(X))
    s = pca.sample(2000, generator=torch.Generator().manual_seed(0))
    var = pca.transform(s).var(0)
    assert torch.allclose(var, pca.explained_variance_, rtol=0.15)
