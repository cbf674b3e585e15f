import time

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import data_file, random_reduced
from torchmocap.errors import FormatError
from torchmocap.io._text import Y_UP_TO_Z_UP
from torchmocap.io.asf_amc import amc_positions, read_amc, read_asf
from torchmocap.io.bvh import read_bvh, write_bvh
from torchmocap.io.kitchen import (read_kitchen_labels, read_kitchen_poses, read_kitchen_sequence,
                                   write_kitchen_labels)
from torchmocap.io.poses import (PoseSequence, export_bvh, export_kitchen_csv, load_pose_sequence,
                                 save_pose_sequence)
from torchmocap.io.trc import read_trc, write_trc

BVH_MINI = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
"""


def test_bvh_channel_orders(tmp_path):
    p = tmp_path / "m.bvh"
    p.write_text(BVH_MINI)
    m = read_bvh(p)
    assert m.names == ("hips", "spine", "spine_end") and m.fps == pytest.approx(25)
    pos = m.positions()
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, 12, 3], [1, 17, 3]], atol=1e-12)
    # frame 2: the spine's Y rotation (last channel) turns about its own y axis: no effect on
    # a point on that axis; the root's 90 deg about y neither.
    np.testing.assert_allclose(pos[1, 2], [1, 17, 3], atol=1e-9)


@pytest.mark.parametrize("text,msg", [
    (BVH_MINI.replace("Frames: 2", "Frames: 3"), "header says 3 frames"),
    (BVH_MINI.replace("1 2 3 90 0 0 0 0 90", "1 2 3 90 0 0 0 x 90"), r"line 20.*'x' is not a number"),
    (BVH_MINI.replace("1 2 3 90 0 0 0 0 90", "1 2 3 90 0 0 0 90"), r"line 20.*expected 9 channel values"),
    (BVH_MINI.replace("CHANNELS 3 Xrotation", "CHANNELS 3 Qrotation"), "unknown channel 'Qrotation'"),
    (BVH_MINI.split("MOTION")[0], "no MOTION section"),
    (BVH_MINI.replace("OFFSET 0 10 0", "OFFSET 0 10"), r"line 8.*OFFSET needs 3 numbers"),
    ("garbage", "starts with HIERARCHY"),
])
def test_bvh_errors_name_file_and_line(tmp_path, text, msg):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(FormatError, match="bad.bvh.*" + msg):
        read_bvh(p)


def test_our_poses_bvh_round_trip(tmp_path, model, spaces):
    sp = spaces["full"]
    x = random_reduced(sp, 25, seed=11)
    poses = sp.to_full(x)
    p = tmp_path / "ours.bvh"
    export_bvh(p, model, poses, fps=25)
    m = read_bvh(p)
    assert m.n_frames == 25 and m.fps == pytest.approx(25)
    pos = m.positions(0.01) @ Y_UP_TO_Z_UP.T
    k = model(poses)
    parts = [m.names.index(n) for n in model.tables.part_names]
    np.testing.assert_allclose(pos[:, parts], k.translations.numpy(), atol=1e-5)
    ends = [model.joint_names.index(e) for e in ("SEH'", "FBL'", "FBR'", "FIL'", "FIR'")]
    ends_bvh = [m.names.index(f"{n}_end") for n in ("SEH", "FBL", "FBR", "FIL", "FIR")]
    np.testing.assert_allclose(pos[:, ends_bvh], k.joints[:, ends].numpy(), atol=1e-5)
    write_bvh(tmp_path / "again.bvh", m)
    np.testing.assert_allclose(read_bvh(tmp_path / "again.bvh").motion, m.motion, atol=1e-6)


def test_native_pose_file_round_trip(tmp_path, model, spaces):
    poses = spaces["full"].to_full(random_reduced(spaces["full"], 5, seed=12))
    seq = PoseSequence(poses, model.lengths, 25.0)
    save_pose_sequence(tmp_path / "p.npz", seq)
    back = load_pose_sequence(tmp_path / "p.npz")
    assert torch.equal(back.poses, poses) and back.fps == 25.0
    np.savez(tmp_path / "bad.npz", poses=np.zeros((3, 10)), lengths=np.zeros(43), fps=25.0)
    with pytest.raises(FormatError, match=r"bad.npz.*\(T, 87\)"):
        load_pose_sequence(tmp_path / "bad.npz")


def test_kitchen_csv_round_trip_and_mismatch(tmp_path, model, spaces):
    poses = spaces["full"].to_full(random_reduced(spaces["full"], 6, seed=13))
    export_kitchen_csv(tmp_path / "poses.csv", model, poses, fps=25)
    kp = read_kitchen_poses(tmp_path / "poses.csv")
    assert kp.joint_names == model.tables.part_names
    np.testing.assert_allclose(kp.positions, model(poses).translations.numpy(), atol=1e-5)
    labels = {"lefthand": ["Reaching"] * 6, "righthand": ["TakingSomething"] * 6, "trunk": ["StandingStill"] * 6}
    write_kitchen_labels(tmp_path / "labels.csv", kp.instance, labels)
    _, lab = read_kitchen_sequence(tmp_path)
    assert lab == labels
    write_kitchen_labels(tmp_path / "labels.csv", kp.instance[:5], {k: v[:5] for k, v in labels.items()})
    with pytest.raises(FormatError, match="5 label rows do not match the 6 pose rows"):
        read_kitchen_sequence(tmp_path)
    (tmp_path / "poses.csv").write_text("instance,time,BECX,BECY\n0,0,1,2\n")
    with pytest.raises(FormatError, match="poses.csv, line 1"):
        read_kitchen_poses(tmp_path / "poses.csv")
    (tmp_path / "poses.csv").write_text("instance,time,BECX,BECY,BECZ\n0,0,1,2,3\n1,0.04,1,x,3\n")
    with pytest.raises(FormatError, match="poses.csv, line 3"):
        read_kitchen_poses(tmp_path / "poses.csv")
    (tmp_path / "labels.csv").write_text("instance,trunk\nzero,StandingStill\n")
    with pytest.raises(FormatError, match="labels.csv, line 2"):
        read_kitchen_labels(tmp_path / "labels.csv")


def test_trc_round_trip_and_errors(tmp_path):
    g = np.random.default_rng(0)
    X = g.normal(size=(10, 4, 3))
    X[3, 1] = np.nan
    write_trc(tmp_path / "m.trc", ["a", "b", "c", "d"], X, 60.0)
    t = read_trc(tmp_path / "m.trc")
    assert t.names == ("a", "b", "c", "d") and t.fps == 60.0
    np.testing.assert_allclose(t.positions, X, atol=1e-6)
    lines = (tmp_path / "m.trc").read_text().splitlines()
    lines[8] = lines[8].replace("\t", "\tzz", 3)
    (tmp_path / "bad.trc").write_text("\n".join(lines))
    with pytest.raises(FormatError, match="bad.trc, line 9"):
        read_trc(tmp_path / "bad.trc")


def test_pose2sim_trc():
    t = read_trc(data_file("pose2sim_demo", "pose2sim_output", "S00_P00_T01_BalancingTrial_0-100.trc"))
    assert len(t.names) == 21 and t.positions.shape == (100, 21, 3) and t.fps == 60
    z = t.positions_z_up()
    head, ankle = t.names.index("Head"), t.names.index("RAnkle")
    assert (z[:, head, 2] > z[:, ankle, 2] + 1.0).all()  # y-up file converted to z-up


def test_cmu_amc_and_bvh_parse_fast():
    asf = read_asf(data_file("cmu", "13.asf"))
    t0 = time.perf_counter()
    amc = read_amc(data_file("cmu", "13_29.amc"), asf)
    t_amc = time.perf_counter() - t0
    assert amc.n_frames == 4592 and t_amc < 3.0
    pos = amc_positions(asf, amc)
    femur = asf.index("lfemur")
    bone = np.linalg.norm(pos[:, femur] - pos[:, asf.parents[femur]], axis=-1)
    np.testing.assert_allclose(bone, asf.lengths[femur], rtol=1e-9)   # rigid bones
    assert 0.35 < asf.lengths[femur] < 0.5                           # metres
    t0 = time.perf_counter()
    bvh = read_bvh(data_file("cmu", "10_01.bvh"))
    assert bvh.n_frames == 802 and time.perf_counter() - t0 < 2.0


def test_asf_amc_errors(tmp_path):
    asf_path = data_file("cmu", "13.asf")
    asf = read_asf(asf_path)
    text = data_file("cmu", "13_29.amc").read_text().splitlines()
    (tmp_path / "t.amc").write_text("\n".join(text[:200]))        # truncated mid-frame
    with pytest.raises(FormatError, match=r"t.amc.*appears in \d+ of \d+ frames"):
        read_amc(tmp_path / "t.amc", asf)
    bad = list(text[:40])
    bad[5] = bad[5].replace("lowerback", "lowerbak")
    (tmp_path / "u.amc").write_text("\n".join(bad))
    with pytest.raises(FormatError, match=r"u.amc, line 6.*unknown bone 'lowerbak'"):
        read_amc(tmp_path / "u.amc", asf)
    lines = asf_path.read_text().splitlines()
    (tmp_path / "t.asf").write_text("\n".join(lines[:40]))
    with pytest.raises(FormatError, match="t.asf.*not closed"):
        read_asf(tmp_path / "t.asf")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=18, max_size=18))
def test_bvh_parser_property(tmp_path, values):
    text = BVH_MINI.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.04\n" + \
        " ".join(repr(v) for v in values[:9]) + "\n" + " ".join(repr(v) for v in values[9:]) + "\n"
    p = tmp_path / "prop.bvh"
    p.write_text(text)
    m = read_bvh(p)
    np.testing.assert_allclose(m.motion.reshape(-1), values)
    write_bvh(tmp_path / "prop2.bvh", m, precision=10)
    np.testing.assert_allclose(read_bvh(tmp_path / "prop2.bvh").motion.reshape(-1), values, atol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(alphabet="0123456789 .-eE\nxyzHIERARCHYOFFSET{}", max_size=200))
def test_bvh_parser_never_crashes_on_garbage(tmp_path, text):
    p = tmp_path / "g.bvh"
    p.write_text(text)
    try:
        read_bvh(p)
    except FormatError:
        pass
