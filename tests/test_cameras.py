import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from conftest import data_file
from torchmocap.cameras.camera import Camera, CameraRig
from torchmocap.cameras.rigs import ceiling_rig, check_layout, circle_azimuths, circle_rig
from torchmocap.errors import FormatError, InputError
from torchmocap.io.calibration import load_cameras, read_caliscope, save_cameras


def random_camera(seed: int, name="c") -> Camera:
    g = np.random.default_rng(seed)
    rvec = g.normal(0, 1.0, 3)
    R = cv2.Rodrigues(rvec)[0]
    K = np.array([[g.uniform(300, 1500), 0, g.uniform(200, 400)], [0, g.uniform(300, 1500), g.uniform(150, 300)], [0, 0, 1]])
    dist = np.concatenate([g.normal(0, 0.1, 2), g.normal(0, 0.005, 2), g.normal(0, 0.02, 1)])
    return Camera(name, K, dist, R, g.normal(0, 0.5, 3) + [0, 0, 5], (640, 480))


def test_projection_matches_opencv():
    cams = [random_camera(s, f"c{s}") for s in range(4)]
    rig = CameraRig(cams)
    g = np.random.default_rng(9)
    P = g.normal(0, 0.7, (2, 50, 3))
    uv, depth = rig.project(torch.tensor(P), return_depth=True)
    assert uv.shape == (2, 4, 50, 2) and depth.shape == (2, 4, 50)
    for c, cam in enumerate(cams):
        for n in range(2):
            ref, _ = cv2.projectPoints(P[n], cam.rvec, cam.t, cam.K, cam.dist[:5])
            np.testing.assert_allclose(uv[n, c].numpy(), ref[:, 0], atol=1e-6)
    back = rig.camera_to_world(rig.world_to_camera(torch.tensor(P)))
    assert torch.allclose(back, torch.tensor(P)[:, None].expand_as(back), atol=1e-12)


def test_camera_validation():
    cam = random_camera(0)
    with pytest.raises(InputError, match="focal lengths must be positive"):
        Camera("bad", np.diag([0, 500, 1.0]), [], cam.R, cam.t, (640, 480))
    with pytest.raises(InputError, match="not orthonormal"):
        Camera("bad", cam.K, [], cam.R * 1.1, cam.t, (640, 480))
    with pytest.raises(InputError, match="not orthonormal"):
        Camera("bad", cam.K, [], -np.eye(3), cam.t, (640, 480))
    with pytest.raises(InputError, match="non-finite"):
        Camera("bad", cam.K, [], cam.R, [0, np.nan, 1], (640, 480))


@pytest.mark.parametrize("fmt,ext", [("toml", "toml"), ("caliscope", "toml"), ("opencv", "yml"),
                                     ("opencv", "xml")])
def test_calibration_round_trip(tmp_path, fmt, ext):
    cams = [random_camera(s, f"cam{s}") for s in range(3)]
    p = tmp_path / f"calib.{ext}"
    save_cameras(p, cams, fmt)
    back = load_cameras(p)
    assert len(back) == 3
    for a, b in zip(cams, back):
        np.testing.assert_allclose(a.K, b.K, atol=1e-9)
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
        np.testing.assert_allclose(a.dist[:5], b.dist[:5], atol=1e-12)
        assert a.size == b.size


def test_calibration_bad_files(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[cam_1]\nname = 'x'\nsize = [10, 10\n")
    with pytest.raises(FormatError, match="c.toml.*invalid TOML"):
        load_cameras(p)
    p.write_text("[cam_1]\nname = 'x'\nsize = [10, 10]\nmatrix = [[1,0,0],[0,1,0],[0,0,1]]\n")
    with pytest.raises(FormatError, match="cam_1.*missing distortions"):
        load_cameras(p)
    p.write_text("[cam_1]\nsize = [10, 10]\nmatrix = [[-5,0,0],[0,5,0],[0,0,1]]\n"
                 "distortions=[0,0,0,0]\nrotation=[0,0,0]\ntranslation=[0,0,0]\n")
    with pytest.raises(FormatError, match="cam_1.*focal lengths must be positive"):
        load_cameras(p)
    p.write_text("[cam_1]\nsize = [10, 10]\nmatrix = [[5,0,0],[0,5,0]]\n"
                 "distortions=[0,0,0,0]\nrotation=[0,0,0]\ntranslation=[0,0,0]\n")
    with pytest.raises(FormatError, match=r"cam_1.matrix.*shape \(3, 3\)"):
        load_cameras(p)
    q = tmp_path / "c.qca.txt"
    q.write_text("<calibration><cameras><camera serial='a'><fov_video left='0'/></camera>")
    with pytest.raises(FormatError, match="invalid XML"):
        load_cameras(q)
    with pytest.raises(FormatError, match="unknown calibration format"):
        (tmp_path / "c.json").write_text("{}")
        load_cameras(tmp_path / "c.json")


def test_pose2sim_toml_and_qca_describe_the_same_rig():
    """The two Pose2Sim files are two different calibrations of the same rig (they differ by
    1-3.4 deg in relative rotation and 2-10 cm in camera spacing), so 1 px agreement is not
    reachable; what is checked is that both readers agree on every convention."""
    a = load_cameras(data_file("pose2sim_demo", "calibration", "Calib_scene.toml"))
    b = load_cameras(data_file("pose2sim_demo", "calibration", "Calib.qca.txt"))
    assert [c.size for c in a] == [c.size for c in b] == [(1088, 1920)] * 4
    for x, y in zip(a, b):
        angle = math.degrees(math.acos(np.clip((np.trace(x.R @ y.R.T) - 1) / 2, -1, 1)))
        assert angle < 3.0
        assert np.linalg.norm(x.centre - y.centre) < 0.15
        assert abs(x.K[0, 0] - y.K[0, 0]) / x.K[0, 0] < 0.01


def test_pose2sim_keypoints_project_into_images():
    from torchmocap.io.trc import read_trc
    trc = read_trc(data_file("pose2sim_demo", "pose2sim_output", "S00_P00_T01_BalancingTrial_0-100.trc"))
    cams = load_cameras(data_file("pose2sim_demo", "calibration", "Calib_scene.toml"))
    X = torch.tensor(trc.positions_z_up()[::10])
    uv, depth = CameraRig(cams).project(X, return_depth=True)
    assert (depth > 0).all()
    w, h = cams[0].size
    inside = (uv[..., 0] > 0) & (uv[..., 0] < w) & (uv[..., 1] > 0) & (uv[..., 1] < h)
    assert inside.float().mean() > 0.95


def test_caliscope_reference_file():
    cams = read_caliscope(data_file("caliscope_4cam", "camera_array.toml"))
    assert [c.name for c in cams] == ["cam_0", "cam_1", "cam_2", "cam_3"]
    assert all(c.size == (1280, 720) for c in cams)
    assert np.linalg.norm(cams[1].centre) < 0.01  # camera 1 is the world origin


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_circle_rig_layout(n):
    cams = circle_rig(n)
    assert len(cams) == n
    check_layout(cams, (0, 0, 0.9))
    rig = CameraRig(cams)
    uv, depth = rig.project(torch.tensor([[[0.0, 0.0, 0.9]]], dtype=torch.float64), return_depth=True)
    assert (depth > 0).all()
    assert torch.allclose(uv[0, :, 0], torch.tensor([[191.5, 143.5]], dtype=torch.float64).expand(n, 2))


def test_ceiling_rig_and_layout_errors():
    cams = ceiling_rig(4)
    assert all(c.centre[2] > 2.5 for c in cams)
    uv = CameraRig(cams).project(torch.tensor([[[0.0, 0.0, 0.9]]], dtype=torch.float64))
    assert torch.allclose(uv[0, :, 0], torch.tensor([[191.5, 143.5]], dtype=torch.float64).expand(4, 2))
    with pytest.raises(InputError):
        ceiling_rig(5)
    opposite = circle_rig(3)
    bad = [opposite[0], Camera("x", opposite[0].K, [], *_mirror(opposite[0]), (384, 288))]
    with pytest.raises(InputError, match="face each other"):
        check_layout(bad, (0, 0, 0.9))
    with pytest.raises(InputError):
        circle_azimuths(13)


def _mirror(cam):
    from torchmocap.cameras.rigs import look_at
    c = cam.centre.copy()
    c[:2] *= -1
    return look_at(c, (0, 0, 0.9))


@settings(max_examples=30, deadline=None)
@given(st.floats(0.3, 3.0))
def test_scaled_camera_keeps_pixel_centres(factor):
    cam = random_camera(1)
    s = cam.scaled(factor)
    P = torch.tensor([[[0.1, -0.2, 0.3]]], dtype=torch.float64)
    u0 = CameraRig([cam]).project(P)[0, 0, 0]
    u1 = CameraRig([s]).project(P)[0, 0, 0]
    assert torch.allclose((u0 + 0.5) * factor - 0.5, u1, atol=1e-9)
