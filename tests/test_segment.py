"""Foreground segmentation of camera footage: background models on a synthetic scene with a
known moving foreground and a cast shadow, the segmentation job (mask folder, caching, scaling,
offsets) and bad input."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from torchmocap.cameras.camera import Camera
from torchmocap.errors import InputError
from torchmocap.io.calibration import load_cameras, write_toml_calibration
from torchmocap.io.masks import open_dataset
from torchmocap.io.video import FrameSource
from torchmocap.segment.background import CodebookBackground, MOG2Background, clean_mask
from torchmocap.segment.run import SegmentOptions, segment

W, H = 160, 120


def _scene(t: int, rng: np.random.Generator, background: np.ndarray):
    """Frame t: the textured background with camera noise, a 'person' box moving right (t >= 0)
    and its shadow on the floor (darkened background, same colour); returns (image, person, shadow)."""
    img = background.astype(np.float32) + rng.normal(0, 2.0, background.shape)
    person = np.zeros((H, W), bool)
    shadow = np.zeros((H, W), bool)
    if t >= 0:
        x0 = 20 + 3 * t
        person[30:95, x0:x0 + 25] = True
        shadow[95:110, x0 + 5:x0 + 45] = True
        img[shadow] *= 0.6
        img[person] = (40, 170, 220)
    return np.clip(img, 0, 255).astype(np.uint8), person, shadow


@pytest.fixture(scope="module")
def background():
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.uniform(40, 200, (H, W, 3)).astype(np.float32), (0, 0), 3)
    return base


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.mark.parametrize("model", [CodebookBackground(), MOG2Background()], ids=["codebook", "mog2"])
def test_background_models_find_the_person_and_not_its_shadow(model, background):
    rng = np.random.default_rng(1)
    model.fit(_scene(-1, rng, background)[0] for _ in range(40))
    ious, shadow_fg = [], []
    for t in range(10):
        img, person, shadow = _scene(t, rng, background)
        m = clean_mask(model.apply(img))
        ious.append(_iou(m, person))
        shadow_fg.append((m & shadow).sum() / shadow.sum())
    assert min(ious) > 0.9, ious
    assert max(shadow_fg) < 0.1, shadow_fg


def test_codebook_drops_what_was_not_background_for_long(background):
    rng = np.random.default_rng(2)
    cb = CodebookBackground(shadows=False)
    # a box standing in the first 10 of 40 training frames is not kept as background
    frames = [_scene(0, rng, background)[0] for _ in range(10)] + [_scene(-1, rng, background)[0] for _ in range(30)]
    cb.fit(frames)
    img, person, shadow = _scene(0, rng, background)
    assert _iou(clean_mask(cb.apply(img)), person | shadow) > 0.9      # shadows are foreground here
    with pytest.raises(InputError, match="not trained"):
        CodebookBackground().apply(img)


def test_codebook_learns_around_an_ignored_subject(background):
    """A box that stands through 30 of 40 learning frames is learned as background (a "ghost":
    missed while there, found where it left); cut out of those frames, the background under
    it is learned from the other 10, each pixel's temporal filter counting its own frames."""
    rng = np.random.default_rng(5)
    frames = [_scene(0, rng, background) for _ in range(30)] + [_scene(-1, rng, background) for _ in range(10)]
    plain = CodebookBackground(shadows=False).fit(f[0] for f in frames)
    cut = CodebookBackground(shadows=False)
    for img, person, shadow in frames:
        cut.partial_fit(img, ignore=(person | shadow) if person.any() else None)
    cut.finish()
    img, person, shadow = _scene(0, rng, background)
    empty = _scene(-1, rng, background)[0]
    assert _iou(clean_mask(plain.apply(img)), person) < 0.1
    assert clean_mask(plain.apply(empty))[person].mean() > 0.9               # the ghost
    assert _iou(clean_mask(cut.apply(img)), person | shadow) > 0.9
    assert not clean_mask(cut.apply(empty)).any()
    with pytest.raises(InputError, match="ignore mask is 80x60"):
        cut.partial_fit(img, ignore=np.zeros((60, 80), bool))


def _write_camera(folder, frames):
    folder.mkdir(parents=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:04d}.png"), f)


def test_segment_job_writes_a_trackable_mask_folder_and_caches(tmp_path, background):
    rng = np.random.default_rng(3)
    frames = [_scene(-1, rng, background)[0] for _ in range(20)] + [_scene(t, rng, background)[0] for t in range(8)]
    for c in ("a", "b"):
        # camera b started recording 2 frames earlier: offset 2 aligns it
        _write_camera(tmp_path / c, ([frames[0]] * 2 if c == "b" else []) + frames)
    K = np.array([[150.0, 0, 79.5], [0, 150, 59.5], [0, 0, 1]])
    cams = [Camera(c, K, np.zeros(5), np.eye(3), np.array([0.0, 0.0, 3.0]), (W, H)) for c in ("a", "b")]
    write_toml_calibration(tmp_path / "cams.toml", cams)
    opts = SegmentOptions(start=20, learn_frames=20, scale=0.5, offsets=(0, 2))
    out = tmp_path / "masks_out"
    s = segment([tmp_path / "a", tmp_path / "b"], tmp_path / "cams.toml", out, opts, progress=False)
    assert s["frames"] == 8 and s["size"] == [[80, 60], [80, 60]]
    data = open_dataset(out)
    assert len(data) == 8 and data.cameras[0].size == (80, 60)
    fa, fb = data.foreground(3)
    person = cv2.resize(_scene(3, rng, background)[1].astype(np.uint8), (80, 60), interpolation=cv2.INTER_NEAREST) > 0
    assert _iou(fa, person) > 0.8 and np.array_equal(fa, fb)
    # the colour frames the masks were made from, for `track --environment`
    ia, ib = data.images(3)
    want = cv2.resize(frames[23], (80, 60), interpolation=cv2.INTER_AREA)[..., ::-1]
    assert ia.shape == (60, 80, 3) and np.abs(ia.astype(int) - want).max() <= 1 and np.array_equal(ia, ib)
    # cached: a deleted mask is recomputed, the others are kept as they are
    keep = (out / "masks" / "a" / "000001.png").stat().st_mtime_ns
    (out / "masks" / "a" / "000005.png").unlink()
    segment([tmp_path / "a", tmp_path / "b"], tmp_path / "cams.toml", out, opts, progress=False)
    assert (out / "masks" / "a" / "000005.png").exists()
    assert (out / "masks" / "a" / "000001.png").stat().st_mtime_ns == keep
    assert json.loads((out / "segment.json").read_text())["method"] == "codebook"
    with pytest.raises(InputError, match="other settings"):
        segment([tmp_path / "a", tmp_path / "b"], tmp_path / "cams.toml", out,
                SegmentOptions(start=20, learn_frames=20, scale=0.5, offsets=(0, 2), method="mog2"), progress=False)


def test_bad_segmentation_input(tmp_path, background):
    rng = np.random.default_rng(4)
    _write_camera(tmp_path / "a", [_scene(-1, rng, background)[0] for _ in range(5)])
    cams = [Camera("a", np.diag([100.0, 100.0, 1.0]), np.zeros(5), np.eye(3), np.zeros(3), (W + 1, H))]
    write_toml_calibration(tmp_path / "c.toml", cams)
    with pytest.raises(InputError, match="161x120"):
        segment([tmp_path / "a"], tmp_path / "c.toml", tmp_path / "o", progress=False)
    with pytest.raises(InputError, match="has 1 cameras but 2 inputs"):
        segment([tmp_path / "a", tmp_path / "a"], tmp_path / "c.toml", tmp_path / "o", progress=False)
    # frames 1 px narrower than the calibration: only --cropped-frames accepts them (cropped at the
    # right edge: same intrinsics, the decoded size); frames larger than it never
    with pytest.raises(InputError, match="cropped-frames"):
        segment([tmp_path / "a"], tmp_path / "c.toml", tmp_path / "o", progress=False)
    segment([tmp_path / "a"], tmp_path / "c.toml", tmp_path / "crop", SegmentOptions(learn_frames=3, cropped=True),
            progress=False)
    fixed = load_cameras(tmp_path / "crop" / "cameras.toml")[0]
    assert fixed.size == (W, H) and np.array_equal(fixed.K, cams[0].K)
    write_toml_calibration(tmp_path / "big.toml", [Camera("a", np.diag([100.0, 100.0, 1.0]), np.zeros(5), np.eye(3),
                                                          np.zeros(3), (W - 1, H))])
    with pytest.raises(InputError, match="calibrated at 159x120.$"):
        segment([tmp_path / "a"], tmp_path / "big.toml", tmp_path / "o", SegmentOptions(cropped=True), progress=False)
    write_toml_calibration(tmp_path / "ok.toml", [Camera("a", np.diag([100.0, 100.0, 1.0]), np.zeros(5), np.eye(3),
                                                         np.zeros(3), (W, H))])
    _write_camera(tmp_path / "small", [np.zeros((60, 80, 3), np.uint8)] * 3)
    with pytest.raises(InputError, match="background frames are 80x60"):
        segment([tmp_path / "a"], tmp_path / "ok.toml", tmp_path / "o2", background=[tmp_path / "small"],
                progress=False)
    with pytest.raises(InputError, match="past its 5 frames"):
        FrameSource(tmp_path / "a", offset=5)
    with pytest.raises(FileNotFoundError):
        FrameSource(tmp_path / "missing.mp4")
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="bad.mp4"):
        FrameSource(tmp_path / "bad.mp4")


def test_video_files_are_read_like_image_folders(tmp_path, background):
    rng = np.random.default_rng(5)
    frames = [_scene(t, rng, background)[0] for t in range(6)]
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (W, H))
    if not w.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG")
    for f in frames:
        w.write(f)
    w.release()
    src = FrameSource(path, offset=2)
    got = list(src.read())
    assert src.frames == 4 and len(got) == 4
    assert np.abs(got[0].astype(int) - frames[2]).mean() < 8          # lossy codec


def test_segment_command(tmp_path, background, capsys):
    from torchmocap.cli import main
    rng = np.random.default_rng(6)
    _write_camera(tmp_path / "a", [_scene(t - 12, rng, background)[0] for t in range(16)])
    write_toml_calibration(tmp_path / "c.toml", [Camera("a", np.diag([150.0, 150.0, 1.0]), np.zeros(5), np.eye(3),
                                                         np.array([0.0, 0.0, 3.0]), (W, H))])
    assert main(["segment", str(tmp_path / "a"), "--calibration", str(tmp_path / "c.toml"), "--out",
                 str(tmp_path / "o"), "--learn-frames", "12", "--frames", "12:16", "--method", "mog2"]) == 0
    data = open_dataset(tmp_path / "o")
    assert len(data) == 4 and _iou(data.foreground(0)[0], _scene(0, rng, background)[1]) > 0.9
    # the clean-up sizes reach the job, are recorded with the masks, and a negative one is refused
    assert main(["segment", str(tmp_path / "a"), "--calibration", str(tmp_path / "c.toml"), "--out",
                 str(tmp_path / "o3"), "--learn-frames", "12", "--frames", "12:16", "--open-px", "1",
                 "--close-px", "3"]) == 0
    seg = json.loads((tmp_path / "o3" / "segment.json").read_text())
    assert (seg["open_px"], seg["close_px"]) == (1, 3)
    assert _iou(open_dataset(tmp_path / "o3").foreground(0)[0], _scene(0, rng, background)[1]) > 0.9
    assert main(["segment", str(tmp_path / "a"), "--calibration", str(tmp_path / "c.toml"), "--out",
                 str(tmp_path / "o4"), "--close-px", "-1"]) == 2
    assert "clean-up sizes must be >= 0 px, got open 3, close -1" in capsys.readouterr().err


def test_footage_of_a_distorted_camera_is_undistorted(tmp_path, background):
    from torchmocap.io.calibration import read_toml_calibration
    rng = np.random.default_rng(7)
    K = np.array([[150.0, 0, 79.5], [0, 150, 59.5], [0, 0, 1]])
    dist = np.array([-0.6, 0.2, 0.0, 0.0, 0.0])
    # footage seen through the lens: distort pinhole images (cv2.remap with the inverse map)
    pts = np.stack(np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32)), -1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(pts, K, dist, P=K).reshape(H, W, 2)          # distorted pixel -> pinhole pixel
    frames, truth = [], []
    for t in range(-12, 4):
        img, person, _ = _scene(t, rng, background)
        frames.append(cv2.remap(img, und[..., 0], und[..., 1], cv2.INTER_LINEAR))
        truth.append(person)
    _write_camera(tmp_path / "a", frames)
    write_toml_calibration(tmp_path / "c.toml", [Camera("a", K, dist, np.eye(3), np.array([0.0, 0.0, 3.0]), (W, H))])
    segment([tmp_path / "a"], tmp_path / "c.toml", tmp_path / "o", SegmentOptions(start=12, learn_frames=12),
            progress=False)
    cam = read_toml_calibration(tmp_path / "o" / "cameras.toml")[0]
    assert not np.any(cam.dist) and np.allclose(cam.K, K)
    mask = open_dataset(tmp_path / "o").foreground(2)[0]
    # the pinhole silhouette (measured IoU 0.92), not the distorted one (the lens image has 0.73)
    assert _iou(mask, truth[14]) > 0.85


def test_footage_to_track_to_overlay(tmp_path):
    """Colour footage painted from a synthetic scene -> segment -> track -> overlay on the footage."""
    from torchmocap import api
    from torchmocap.body import BodyModel
    from torchmocap.cli import main
    from torchmocap.io.poses import PoseSequence, save_pose_sequence
    from torchmocap.sim.motion import Motion, builtin_motion
    from torchmocap.sim.scene import SceneOptions, write_scene
    model = BodyModel()
    motion = Motion(builtin_motion(model, 4), model.lengths, 25.0, "built-in").restricted("tracking")
    scene = write_scene(tmp_path / "scene", motion, SceneOptions(size=(192, 144)), sheet=False, progress=False)
    data = open_dataset(scene)
    rng = np.random.default_rng(8)
    for c, cam in enumerate(data.cameras):
        bg = cv2.GaussianBlur(rng.uniform(40, 200, (144, 192, 3)).astype(np.float32), (0, 0), 3)
        frames = [bg + rng.normal(0, 2, bg.shape) for _ in range(10)]
        for t in range(4):
            f = bg + rng.normal(0, 2, bg.shape)
            f[data.foreground(t)[c]] = (60, 90, 170)
            frames.append(f)
        _write_camera(tmp_path / "foot" / cam.name, [np.clip(f, 0, 255).astype(np.uint8) for f in frames])
    names = [c.name for c in data.cameras]
    api.segment_footage([tmp_path / "foot" / n for n in names], scene / "cameras.toml", tmp_path / "masks",
                        frames="10:14", learn_frames=10, progress=False)
    init = tmp_path / "init.npz"
    save_pose_sequence(init, PoseSequence(motion.poses[:1], model.lengths, 25.0))
    api.track_dataset(tmp_path / "masks", tmp_path / "run", init=str(init), body=str(init), preset="bihs_fast",
                      particles_scale=0.3, progress=False)
    assert main(["overlay", str(tmp_path / "run")]) == 0
    cap = cv2.VideoCapture(str(tmp_path / "run" / "overlay_footage.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4 and int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 3 * 194
    ok, img = cap.read()
    assert ok and (img[..., 2].astype(int) - img[..., 1] > 80).any()      # the red outline is drawn
    from torchmocap.segment.overlay import footage_overlay
    api.track_dataset(scene, tmp_path / "run2", preset="bihs_fast", particles_scale=0.3, frames="0:1", progress=False)
    with pytest.raises(InputError, match="segment.json"):
        footage_overlay(tmp_path / "run2")
    # segment again with the track's body cut out of the learning frames (now the footage's own,
    # the subject's included): footage frame 10 + k is the track's pose k
    from torchmocap.segment.run import tracked_body
    foot = [tmp_path / "foot" / n for n in names]
    api.segment_footage(foot, scene / "cameras.toml", tmp_path / "masks2", frames="10:14", learn_frames=14,
                        exclude_track=tmp_path / "run", progress=False)
    again, first = open_dataset(tmp_path / "masks2"), open_dataset(tmp_path / "masks")
    # the subject's pixels were cut out, so learning from its frames matches learning from empty ones
    assert all(_iou(again.foreground(t)[c], first.foreground(t)[c]) > 0.99 for t in range(4) for c in range(3))
    # a new version of the track makes those masks stale: the folder refuses it
    from torchmocap.io.poses import load_pose_sequence
    seq = load_pose_sequence(tmp_path / "run" / "poses.npz")
    save_pose_sequence(tmp_path / "run" / "poses.npz", PoseSequence(seq.poses + 0.01, seq.lengths, seq.fps))
    with pytest.raises(InputError, match="other settings"):
        api.segment_footage(foot, scene / "cameras.toml", tmp_path / "masks2", frames="10:14", learn_frames=14,
                            exclude_track=tmp_path / "run", progress=False)
    settings = json.loads((tmp_path / "masks" / "segment.json").read_text())
    body = tracked_body(tmp_path / "run", settings, open_dataset(tmp_path / "masks").cameras, 3)
    assert body.mask(9, 0) is None and body.mask(14, 0) is None
    cover = body.mask(10, 1)
    assert cover[data.foreground(0)[1]].mean() > 0.95 and cover.sum() < 3 * data.foreground(0)[1].sum()
    with pytest.raises(InputError, match="settings of the codebook"):
        api.segment_footage(foot, scene / "cameras.toml", tmp_path / "m3", method="mog2",
                            exclude_track=tmp_path / "run", progress=False)
    with pytest.raises(InputError, match="which segment did not write"):
        api.segment_footage(foot, scene / "cameras.toml", tmp_path / "m4", exclude_track=tmp_path / "run2",
                            progress=False)
    with pytest.raises(InputError, match="other inputs or offsets"):
        api.segment_footage(foot, scene / "cameras.toml", tmp_path / "m5", offsets=[1, 1, 1],
                            exclude_track=tmp_path / "run", progress=False)
