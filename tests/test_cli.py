import subprocess
import sys

import numpy as np
import pytest

from torchmocap.cli import main
from torchmocap.io.bvh import read_bvh
from torchmocap.io.calibration import load_cameras
from torchmocap.io.poses import load_pose_sequence
from torchmocap.track.run import TrackOptions


def test_demo_writes_everything(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "20"]) == 0
    text = capsys.readouterr().out
    assert f"tracking ({TrackOptions().preset}, " in text and "poses/s" in text
    seq = load_pose_sequence(tmp_path / "demo_poses.npz")
    assert seq.poses.shape == (20, 87)
    assert read_bvh(tmp_path / "demo.bvh").n_frames == 20
    for f in ("poses.csv", "demo_body.glb", "demo_views.png", "track/overlay.mp4", "track/poses.bvh",
              "track/errors.png"):
        assert (tmp_path / f).stat().st_size > 1000
    assert "joint error vs ground truth: mean" in text


def test_convert_mesh_rig_calib(tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--frames", "5"]) == 0
    p = tmp_path / "demo_poses.npz"
    assert main(["convert", str(p), str(tmp_path / "x.bvh")]) == 0
    assert main(["convert", str(p), str(tmp_path / "x.csv")]) == 0
    assert main(["mesh", str(p), str(tmp_path / "b.obj"), "--frame", "2"]) == 0
    assert main(["rig", str(tmp_path / "rig.toml"), "-n", "4"]) == 0
    assert main(["calib", str(tmp_path / "rig.toml"), str(tmp_path / "rig.yml")]) == 0
    a, b = load_cameras(tmp_path / "rig.toml"), load_cameras(tmp_path / "rig.yml")
    assert len(a) == len(b) == 4 and np.allclose(a[2].R, b[2].R)


def test_cli_errors_are_clear(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n")
    assert main(["retarget", str(bad), "--out", str(tmp_path / "o.npz")]) == 2
    assert "bad.bvh" in capsys.readouterr().err
    assert main(["mesh", str(tmp_path / "missing.npz"), str(tmp_path / "m.obj")]) == 2
    assert main(["convert", str(tmp_path / "missing.npz"), str(tmp_path / "m.txt")]) == 2


@pytest.mark.parametrize("cmd", ["demo", "info", "retarget", "convert", "calib", "rig", "mesh", "scene", "track",
                                 "learn", "recognize", "kitchen"])
def test_help_for_every_command(cmd):
    r = subprocess.run([sys.executable, "-m", "torchmocap.cli", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage" in r.stdout


def test_learn_and_recognize_on_tum_layout_sequences(tmp_path, capsys):
    """Two labelled sequences in the TUM-kitchen layout, written by the package: learn a graph
    from one, recognise the other, score it against its labels."""
    from _activities import labelled_track

    from torchmocap.body import BodyModel
    from torchmocap.io.kitchen import write_kitchen_labels, write_kitchen_poses
    model = BodyModel()
    for name, segs, heading in (("train", [("step", 5, 0.0), ("wave", 5, 0.0)], 0.0),
                                ("test", [("wave", 4, 1.0), ("step", 4, 0.5)], 2.0)):
        track, lab = labelled_track(model, segs, heading=heading)
        d = tmp_path / name
        d.mkdir()
        write_kitchen_poses(d / "poses.csv", model.tables.part_names, track.positions, 25.0)
        write_kitchen_labels(d / "labels.csv", np.arange(len(lab)), {"trunk": list(lab)})
    assert main(["learn", str(tmp_path / "train"), "--out", str(tmp_path / "g.npz")]) == 0
    assert "vertices from 1 sequences" in capsys.readouterr().out
    # 5 s of each activity is too little for the default motion features (few snippets of
    # stepping, matched phase by phase); eq 6.5 on raw snippets tells them apart by posture
    assert main(["recognize", str(tmp_path / "g.npz"), str(tmp_path / "test"), "--out", str(tmp_path / "r"),
                 "--labels", str(tmp_path / "test" / "labels.csv"), "--features", "snippet"]) == 0
    out = capsys.readouterr().out
    acc = float(out.split("frame accuracy ")[1].split(" %")[0])
    assert acc > 85
    assert (tmp_path / "r" / "confusion_trunk.png").stat().st_size > 1000
    assert (tmp_path / "r" / "labels.csv").read_text().startswith("instance,trunk")
    (tmp_path / "bad.npz").write_text("x")
    assert main(["recognize", str(tmp_path / "bad.npz"), str(tmp_path / "test"), "--out", str(tmp_path / "r")]) == 2
    assert "bad.npz" in capsys.readouterr().err
    assert main(["learn", str(tmp_path / "train"), "--out", str(tmp_path / "h.npz"), "--labels",
                 str(tmp_path / "test" / "labels.csv")]) == 2       # 200 label rows for 250 frames
    assert "label rows" in capsys.readouterr().err


def test_view_draws_the_body_in_3d(tmp_path):
    import cv2

    from torchmocap.body import BodyModel
    from torchmocap.io.poses import PoseSequence, save_pose_sequence
    from torchmocap.sim.motion import builtin_motion
    model = BodyModel()
    save_pose_sequence(tmp_path / "p.npz", PoseSequence(builtin_motion(model, 4), model.lengths, 25.0))
    assert main(["view", str(tmp_path / "p.npz"), "--out", str(tmp_path / "v.mp4"), "--png", str(tmp_path / "png"),
                 "--size", "200x160", "--frames", "1:4"]) == 0
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    img = cv2.imread(str(tmp_path / "png" / "000000.png"))
    assert img.shape == (160, 200, 3)
    blue = (img[..., 0].astype(int) - img[..., 2] > 60).sum()     # left parts
    red = (img[..., 2].astype(int) - img[..., 0] > 60).sum()      # right parts
    assert blue > 50 and red > 50
    assert main(["view", str(tmp_path / "p.npz")]) == 2            # nothing to write: a clear error


def test_kitchen_scene_is_a_tum_layout_sequence(tmp_path, capsys):
    """`scene --kitchen --labels` writes colour images, the door's foreground and the TUM-kitchen
    poses.csv / labels.csv of the scene; at 96x72 the body is too small for the appearance model,
    and `track --environment` says so."""
    from torchmocap.io.kitchen import read_kitchen_sequence
    from torchmocap.io.scene import read_scene
    labels = tmp_path / "labels.csv"
    labels.write_text("frame,label\n" + "".join(f"{i},{'A' if i < 10 else 'B'}\n" for i in range(200)))
    out = tmp_path / "k"
    assert main(["scene", str(out), "--kitchen", "--frames", "4", "--size", "96x72", "--labels", str(labels),
                 "--no-sheet"]) == 0
    s = read_scene(out)
    assert len(s.cameras) == 4 and s.blocking() is not None and s.images(3)[0].shape == (72, 96, 3)
    poses, lab = read_kitchen_sequence(out)
    assert lab["label"] == ["A", "A", "B", "B"]            # 25 Hz frames of 120 Hz labels
    capsys.readouterr()
    assert main(["track", str(out), str(tmp_path / "t"), "--environment", "--preset", "bihs_fast"]) == 2
    assert "appearance model learned nothing" in capsys.readouterr().err
    bad = tmp_path / "bad_labels.csv"
    bad.write_text("frame,label\n0,A\n")
    assert main(["scene", str(tmp_path / "k2"), "--frames", "4", "--size", "96x72", "--labels", str(bad)]) == 2


def test_scene_with_a_second_person_from_mocap(tmp_path, capsys):
    from conftest import data_file

    from torchmocap.io.scene import read_scene
    a, b = data_file("cmu", "13_29.amc"), data_file("cmu", "14_14.amc")
    out = tmp_path / "two"
    assert main(["scene", str(out), "--source", str(a), "--start", "20", "--duration", "0.4", "--size", "96x72",
                 "--second-person", str(b), "--second-offset", "1.0,0.5", "--no-sheet"]) == 0
    s = read_scene(out)
    assert s.people == 2 and len(s.person(1).poses) == len(s)
    assert main(["scene", str(tmp_path / "x"), "--second-person", str(b), "--second-offset", "1"]) == 2
    # both people tracked together, one result folder each
    fast = ["--preset", "bihs_fast", "--particles-scale", "0.3"]
    assert main(["track", str(out), str(tmp_path / "t"), "--people", "0", "1", *fast]) == 0
    printed = capsys.readouterr().out
    assert "person 0:" in printed and "person 1:" in printed and printed.count("joint error vs ground truth") == 2
    assert all((tmp_path / "t" / f"person{p}" / "poses.npz").exists() for p in (0, 1))
    assert main(["track", str(out), str(tmp_path / "u"), "--people", "0", "1", "--person", "1", *fast]) == 2
    assert "without --person" in capsys.readouterr().err
