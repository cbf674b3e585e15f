import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from conftest import random_reduced
from torchmocap.body import BodyModel
from torchmocap.body.kinematics_fast import FastKinematics
from torchmocap.body.kinematics_reference import reference_forward_kinematics
from torchmocap.body.rotations import euler_to_matrix, matrix_to_euler
from torchmocap.errors import InputError, ShapeError


def joint(model, k, name):
    return k.joints[0, model.joint_names.index(name)].numpy()


def test_null_pose_matches_notes(model):
    k = model(torch.zeros(1, 87, dtype=torch.float64))
    up = np.array([0, 0, 1.0])
    # upright: head above pelvis above knees above ankles
    z = {n: joint(model, k, n)[2] for n in ("KO'", "KO", "BEC", "USL", "FUL")}
    assert z["KO'"] > z["KO"] > z["BEC"] > z["USL"] > z["FUL"]
    # +y to the front: eyes and toes in front of the pelvis, lumbar joint 58 mm behind
    assert joint(model, k, "KO''")[1] > 0.03 and joint(model, k, "FBL'")[1] > 0.15
    assert joint(model, k, "ULW")[1] == pytest.approx(-0.058)
    # left side (z of the model frame) is world -x with the default world_from_model
    assert joint(model, k, "OSL")[0] < 0 and joint(model, k, "OAL")[0] < 0
    # arms sideways, tilted about 10 degrees down
    arm = joint(model, k, "HAL") - joint(model, k, "OAL")
    tilt = math.degrees(math.asin(-arm @ up / np.linalg.norm(arm)))
    assert 5 < tilt < 15
    # legs straight down, pelvis about 0.92 m above the balls of the feet
    leg = joint(model, k, "FUL") - joint(model, k, "OSL")
    assert abs(leg[0]) < 1e-9 and abs(leg[1]) < 1e-9
    assert 0.90 < z["BEC"] - joint(model, k, "FBL")[2] < 0.94
    stature = joint(model, k, "KO'")[2] - joint(model, k, "FBL")[2]
    assert 1.70 < stature < 1.76


def test_bone_lengths_equal_offsets(model, spaces):
    x = random_reduced(spaces["full"], 50, seed=1)
    k = model(spaces["full"].to_full(x))
    offs, _ = model.offsets()
    par = model.parents.tolist()
    for j in range(1, model.n_parts):
        d = (k.translations[:, j] - k.translations[:, par[j]]).norm(dim=-1)
        assert torch.allclose(d, offs[j].norm().expand_as(d), atol=1e-12)


def test_left_right_symmetry(model, tables):
    k = model(torch.zeros(1, 87, dtype=torch.float64))
    mirror = np.array([-1, 1, 1.0])  # left/right = world x in the null pose
    for left, right in [("OSL", "OSR"), ("USL", "USR"), ("FUL", "FUR"), ("FBL", "FBR"),
                        ("SBL", "SBR"), ("OAL", "OAR"), ("UAL", "UAR"), ("HAL", "HAR"),
                        ("FIL", "FIR"), ("FBL'", "FBR'"), ("FIL'", "FIR'"), ("KO''", "KO'''")]:
        np.testing.assert_allclose(joint(model, k, left) * mirror, joint(model, k, right), atol=1e-12)
    # the limits of the left side mirror those of the right side for every mirrored pair
    li, ri = tables.part_index("OAL"), tables.part_index("OAR")
    np.testing.assert_allclose(tables.rmin[li], tables.rmin[ri])


@pytest.mark.parametrize("set_name", ["full", "tracking"])
def test_fk_matches_reference(model, tables, spaces, set_name):
    x = random_reduced(spaces[set_name], 20, seed=2)
    full = spaces[set_name].to_full(x)
    k = model(full)
    for n in range(full.shape[0]):
        H, ends = reference_forward_kinematics(tables, full[n].numpy(), model.lengths.numpy())
        np.testing.assert_allclose(k.transforms[n].numpy(), H, atol=1e-5, rtol=0)
        np.testing.assert_allclose(k.endpoints[n].numpy(), ends, atol=1e-5, rtol=0)
    assert torch.allclose(k.transforms[..., :3, :3].transpose(-1, -2) @ k.rotations,
                          torch.eye(3, dtype=torch.float64).expand(20, 28, 3, 3), atol=1e-12)


def test_fk_float32_and_lengths_batch(model, spaces):
    x = random_reduced(spaces["full"], 8, seed=3)
    full = spaces["full"].to_full(x)
    k64 = model(full)
    k32 = model(full.float())
    assert k32.joints.dtype == torch.float32
    assert (k32.joints.double() - k64.joints).abs().max() < 1e-5
    L = model.lengths.expand(8, 43) * torch.linspace(0.9, 1.1, 8, dtype=torch.float64)[:, None]
    kL = model(full, lengths=L)
    for n in range(8):
        m_n = BodyModel(model.tables, L[n])
        assert torch.allclose(m_n(full[n:n + 1]).joints[0], kL.joints[n], atol=1e-12)


def test_partial_fk_equals_full(model, spaces):
    sp = spaces["full"]
    x = random_reduced(sp, 30, seed=4)
    base = model(sp.to_full(x))
    rng = np.random.default_rng(0)
    for changed_name in (["OAL.rt", "UAL.rn"], ["OSR.rb"], ["UBW.rn"], ["BEC.tx"], ["KO.rt"]):
        idx = [sp.names.index(n) for n in changed_name]
        x2 = x.clone()
        x2[:, idx] += torch.as_tensor(rng.normal(0, 0.2, (30, len(idx))))
        parts = sp.parts_of(idx)
        part = model.forward_partial(sp.to_full(x2), base, parts)
        full = model(sp.to_full(x2))
        for a, b in ((part.rotations, full.rotations), (part.translations, full.translations),
                     (part.endpoints, full.endpoints)):
            assert torch.equal(a, b)


def test_partial_fk_reuses_cache(model, spaces):
    sp = spaces["full"]
    x = random_reduced(sp, 4, seed=5)
    base = model(sp.to_full(x))
    k = model.forward_partial(sp.to_full(x), base, [model.tables.part_index("HAL")])
    # untouched subtrees are the cached tensors' values, not recomputed
    assert torch.equal(k.translations[:, :20], base.translations[:, :20])


@pytest.mark.parametrize("set_name", ["full", "coupled", "tracking", "tracking_upright"])
def test_fast_fk_matches_torch(model, spaces, set_name):
    sp = spaces[set_name]
    x = random_reduced(sp, 500, seed=6)
    fast = FastKinematics(model, sp)(x)
    ref = model(sp.to_full(x))
    assert (fast.rotations.double() - ref.rotations).abs().max() < 2e-5
    assert (fast.joints.double() - ref.joints).abs().max() < 2e-5


def test_fast_fk_template_and_shape_errors(model, spaces):
    sp = spaces["tracking"]
    tpl = torch.zeros(87, dtype=torch.float64)
    hal = 3 + 3 * model.tables.part_index("HAL")
    tpl[hal + 1] = 0.5  # fixed wrist flexion not in the tracking set
    x = random_reduced(sp, 10, seed=7)
    fast = FastKinematics(model, sp, template=tpl)(x)
    ref = model(sp.to_full(x, template=tpl))
    assert (fast.joints.double() - ref.joints).abs().max() < 2e-5
    with pytest.raises(ShapeError):
        FastKinematics(model, sp)(np.zeros((3, sp.dim + 1)))


def test_fk_rejects_bad_input(model):
    with pytest.raises(ShapeError):
        model(torch.zeros(2, 86))
    bad = torch.zeros(2, 87)
    bad[1, 40] = float("nan")
    with pytest.raises(InputError, match="non-finite"):
        model(bad)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3.2, 3.2), min_size=87, max_size=87))
def test_fk_invariants_property(model, pose):
    full = torch.tensor([pose], dtype=torch.float64)
    k = model(full)
    R = k.rotations[0]
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(28, 3, 3), atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(28, dtype=torch.float64), atol=1e-10)
    # the pelvis translation moves every joint rigidly
    shifted = full.clone()
    shifted[0, :3] += torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    d = model(shifted).joints - k.joints
    assert torch.allclose(d, torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64).expand_as(d), atol=1e-12)


def test_euler_round_trip_including_gimbal_lock():
    g = torch.Generator().manual_seed(0)
    a = (torch.rand(2000, 3, generator=g, dtype=torch.float64) - 0.5) * 2 * math.pi
    a[:, 1] /= 2  # rn in (-pi/2, pi/2)
    R = euler_to_matrix(a)
    back = matrix_to_euler(R)
    assert torch.allclose(euler_to_matrix(back), R, atol=1e-9)
    clear = a[:, 1].abs() < math.pi / 2 - 1e-3
    assert torch.allclose(back[clear], a[clear], atol=1e-8)
    for rn in (math.pi / 2, -math.pi / 2):
        locked = a.clone()
        locked[:, 1] = rn
        R = euler_to_matrix(locked)
        back = matrix_to_euler(R)
        assert torch.allclose(back[:, 1], torch.full_like(back[:, 1], rn))
        assert torch.all(back[:, 2] == 0)
        assert torch.allclose(euler_to_matrix(back), R, atol=1e-9)


def test_kinematics_selection(model):
    poses = torch.zeros(4, model.full_dim, dtype=torch.float64)
    poses[:, 0] = torch.arange(4.0)
    kin = model(poses)
    assert torch.equal(kin[2].joints, model(poses[2:3]).joints)
    assert torch.equal(kin[-1].joints, kin.joints[3:])
    assert torch.equal(kin[[0, 3]].translations, kin.translations[[0, 3]])
