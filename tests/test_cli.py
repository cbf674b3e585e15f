import subprocess
import sys

import numpy as np
import pytest

from torchmocap.cli import main
from torchmocap.io.bvh import read_bvh
from torchmocap.io.calibration import load_cameras
from torchmocap.io.poses import load_pose_sequence


def test_demo_writes_everything(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "20"]) == 0
    text = capsys.readouterr().out
    assert "tracking" in text and "poses/s" in text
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


@pytest.mark.parametrize("cmd", ["demo", "info", "retarget", "convert", "calib", "rig", "mesh", "scene", "track"])
def test_help_for_every_command(cmd):
    r = subprocess.run([sys.executable, "-m", "torchmocap.cli", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage" in r.stdout
