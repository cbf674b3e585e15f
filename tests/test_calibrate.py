"""ChArUco multi-camera calibration: synthetic cameras with known poses (the board warped into
each view), the mirrored back side of a double-sided board, bad input, and the real caliscope
session against caliscope's own calibration."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from torchmocap.calibrate.board import BoardDetector, BoardSpec
from torchmocap.calibrate.solve import calibrate
from torchmocap.cameras.rigs import look_at
from torchmocap.errors import FormatError, InputError

SPEC = BoardSpec(4, 5, 0.054, 0.0405)
PPM = 4000                                     # board image pixels per metre
CALISCOPE = Path(__file__).resolve().parents[2] / "shared" / "data" / "caliscope_4cam"


def _board_image():
    return SPEC.cv_board().generateImage((int(SPEC.columns * SPEC.square * PPM),
                                          int(SPEC.rows * SPEC.square * PPM)), marginSize=0)


def _view(board_img, K, R, t, Rb, tb, size):
    """The board (pose Rb, tb in the world) seen by camera (R, t): a perspective warp of the
    board image (its pixel u covers board x = (u + 0.5) / PPM) onto a grey background."""
    Rc, tc = R @ Rb, R @ tb + t                                     # board -> camera
    A = np.array([[1 / PPM, 0, 0.5 / PPM], [0, 1 / PPM, 0.5 / PPM], [0, 0, 1]])
    H = K @ np.c_[Rc[:, 0], Rc[:, 1], tc] @ A
    return cv2.warpPerspective(board_img, H, size, flags=cv2.INTER_AREA, borderValue=128)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """Three 800x600 cameras around the origin, 24 frames of a board moving near it."""
    root = tmp_path_factory.mktemp("calib")
    size = (800, 600)
    K = np.array([[700.0, 0, 400], [0, 700, 300], [0, 0, 1]])
    centres = [(0.9, -0.3, 0.3), (0.2, -1.0, 0.35), (-0.7, -0.7, 0.25)]
    cams = [look_at(c, (0.0, 0.0, 0.0)) for c in centres]
    rng = np.random.default_rng(0)
    board_img = _board_image()
    for i in range(len(cams)):
        (root / f"cam{i}").mkdir()
    toward = np.mean(centres, 0) / np.linalg.norm(np.mean(centres, 0))
    for f in range(24):
        n = toward + rng.normal(0, 0.35, 3)                  # board normal, roughly at the cameras
        n /= np.linalg.norm(n)
        x = np.cross([0, 0, 1.0], n)
        x /= np.linalg.norm(x)
        y = np.cross(n, x)
        spin = rng.uniform(-0.4, 0.4)
        x, y = np.cos(spin) * x + np.sin(spin) * y, -np.sin(spin) * x + np.cos(spin) * y
        Rb = np.c_[x, y, -n]                                # board z points away from the cameras
        tb = rng.normal(0, 0.12, 3) - Rb @ np.array([0.108, 0.135, 0.0])   # board centre near 0
        for i, (R, t) in enumerate(cams):
            cv2.imwrite(str(root / f"cam{i}" / f"{f:03d}.png"), _view(board_img, K, R, t, Rb, tb, size))
    return root, K, cams


def test_detector_finds_the_board_and_its_mirrored_back():
    img = np.pad(_board_image(), 40, constant_values=128)
    det = BoardDetector(SPEC)
    ids, px = det(img)
    assert len(ids) == (SPEC.columns - 1) * (SPEC.rows - 1)
    assert np.abs(px - (SPEC.corners[ids, :2] * PPM - 0.5 + 40)).max() < 1.0
    ids_m, px_m = det(img[:, ::-1].copy())              # the back of a double-sided board
    order = np.argsort(ids_m)
    assert np.array_equal(ids_m[order], np.sort(ids))
    mirrored = np.c_[img.shape[1] - 1 - px[np.argsort(ids), 0], px[np.argsort(ids), 1]]
    assert np.abs(px_m[order] - mirrored).max() < 1.0
    assert det(np.full((200, 200), 128, np.uint8)) is None


def _pose_errors(cams, out, ref):
    """Per camera: centre error (m) and rotation error (deg) in camera ``ref``'s frame."""
    R0, t0 = cams[ref]
    errs = []
    for (R, t), c in zip(cams, out):
        centre = R0 @ (-R.T @ t) + t0
        ang = np.degrees(np.arccos(np.clip((np.trace(c.R @ (R @ R0.T).T) - 1) / 2, -1, 1)))
        errs.append((float(np.linalg.norm(c.centre - centre)), float(ang)))
    return errs


def test_calibration_recovers_known_cameras(synthetic):
    from torchmocap.cameras.camera import Camera
    root, K, cams = synthetic
    videos = [root / f"cam{i}" for i in range(3)]
    # with the true intrinsics: extrinsics to a few millimetres
    given = [Camera(f"c{i}", K, np.zeros(5), np.eye(3), np.zeros(3), (800, 600)) for i in range(3)]
    out, report = calibrate(videos, SPEC, intrinsics=given, reference=1, progress=False)
    assert np.allclose(out[1].R, np.eye(3)) and np.allclose(out[1].t, 0)
    assert all(d < 0.005 and a < 0.3 for d, a in _pose_errors(cams, out, 1)), _pose_errors(cams, out, 1)
    assert max(report.reprojection_rms.values()) < 0.5 and report.intrinsic_rms["cam0"] is None
    assert report.shared_frames >= 18
    # intrinsics from the same ~20 board views: looser (measured 0.5 / 1.1 cm, 1.2 / 3.1 deg:
    # principal point errors trade against the orientation)
    out, report = calibrate(videos, SPEC, reference=0, progress=False)
    assert all(d < 0.02 and a < 4.0 for d, a in _pose_errors(cams, out, 0)), _pose_errors(cams, out, 0)
    assert all(abs(c.K[0, 0] / K[0, 0] - 1) < 0.02 for c in out)
    assert max(report.reprojection_rms.values()) < 0.5


def test_bad_calibration_input(tmp_path, synthetic):
    root, _, _ = synthetic
    with pytest.raises(InputError, match="at least two"):
        calibrate([root / "cam0"], SPEC, progress=False)
    with pytest.raises(FileNotFoundError):
        calibrate([root / "cam0", tmp_path / "missing.mp4"], SPEC, progress=False)
    (tmp_path / "empty").mkdir()
    for i in range(3):
        cv2.imwrite(str(tmp_path / "empty" / f"{i}.png"), np.full((100, 100), 128, np.uint8))
    with pytest.raises(InputError, match="different frame counts"):
        calibrate([root / "cam0", tmp_path / "empty"], SPEC, progress=False)
    for i in range(3, 24):
        cv2.imwrite(str(tmp_path / "empty" / f"{i}.png"), np.full((100, 100), 128, np.uint8))
    with pytest.raises(InputError, match="empty: the board was found in only 0 frames"):
        calibrate([root / "cam0", tmp_path / "empty"], SPEC, progress=False)
    (tmp_path / "b.toml").write_text("columns = 1\nrows = 5\n")
    with pytest.raises(FormatError, match="columns"):
        BoardSpec.from_toml(tmp_path / "b.toml")
    (tmp_path / "c.toml").write_text('columns = 4\nrows = 5\nsquare_size_override_cm = 5.4\ndictionary = "DICT_X"\n')
    with pytest.raises(FormatError, match="dictionary"):
        BoardSpec.from_toml(tmp_path / "c.toml")


@pytest.mark.skipif(not (CALISCOPE / "camera_array.toml").exists(),
                    reason="../shared/data/caliscope_4cam is not available")
def test_real_session_agrees_with_caliscope():
    from torchmocap.io.calibration import read_caliscope
    ref = read_caliscope(CALISCOPE / "camera_array.toml")
    spec = BoardSpec.from_toml(CALISCOPE / "charuco.toml")
    assert spec.inverted and abs(spec.square - 0.054) < 1e-9
    videos = [CALISCOPE / "extrinsic_videos" / f"cam_{i}.mp4" for i in range(4)]
    cams, report = calibrate(videos, spec, intrinsics=ref, reference=1, progress=False)
    R1, t1 = ref[1].R, ref[1].t
    for ours, theirs in zip(cams, ref):
        assert np.linalg.norm(ours.centre - (R1 @ theirs.centre + t1)) < 0.02, ours.name   # measured 0.4 cm
    assert max(report.reprojection_rms.values()) < 1.5


def test_calibrate_command_writes_a_calibration_the_package_reads(synthetic, tmp_path):
    import json

    from torchmocap.cameras.camera import Camera
    from torchmocap.cli import main
    from torchmocap.io.calibration import load_cameras, write_toml_calibration
    root, K, cams = synthetic
    board = tmp_path / "board.toml"
    board.write_text("columns = 4\nrows = 5\nsquare_size_override_cm = 5.4\naruco_scale = 0.75\n"
                     'dictionary = "DICT_4X4_1000"\ninverted = false\n')
    intr = tmp_path / "intr.toml"
    write_toml_calibration(intr, [Camera(f"c{i}", K, np.zeros(5), np.eye(3), np.zeros(3), (800, 600))
                                  for i in range(3)])
    out = tmp_path / "calib.toml"
    assert main(["calibrate", *(str(root / f"cam{i}") for i in range(3)), "--board", str(board), "--out", str(out),
                 "--intrinsics", str(intr), "--names", "a", "b", "c"]) == 0
    back = load_cameras(out)
    assert [c.name for c in back] == ["a", "b", "c"] and np.allclose(back[0].R, np.eye(3))
    assert all(d < 0.005 for d, _ in _pose_errors(cams, back, 0))
    rep = json.loads((tmp_path / "calib.toml.report.json").read_text())
    assert set(rep["reprojection_rms"]) == {"a", "b", "c"} and rep["shared_frames"] >= 18
