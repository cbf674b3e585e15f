"""Synthetic scenes: round trip, zero error of the ground truth, realism controls, resume."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from conftest import data_file
from torchmocap.body import BodyModel
from torchmocap.body.outer import OuterShape
from torchmocap.cli import main
from torchmocap.errors import FormatError, InputError
from torchmocap.io.scene import frame_name, read_scene
from torchmocap.render.silhouette import SilhouetteRenderer
from torchmocap.sim.motion import Motion, resample_poses, resample_positions, resample_times
from torchmocap.sim.noise import SegmentationNoise
from torchmocap.sim.objects import default_door, default_dynamic_objects, default_occluder
from torchmocap.sim.scene import SceneOptions, builtin_scene_motion, fitting_radius, frames_out_of_view, write_scene

SMALL = dict(size=(96, 72))


def _ground_truth_errors(scene):
    """``(T, C)`` shape errors of the scene's ground truth against its own masks."""
    model = BodyModel(lengths=scene.render_lengths)
    ell = OuterShape(model.tables).primitives(model.lengths, scene.render_scale)
    renderer = SilhouetteRenderer(scene.cameras, ell)
    kin = model(scene.poses)
    return torch.stack([renderer.score(kin[t], renderer.observe(scene.foreground(t))).error[0]
                        for t in range(len(scene))])


def test_builtin_scene_round_trip_and_zero_error(tmp_path):
    motion = builtin_scene_motion(12)
    write_scene(tmp_path / "s", motion, SceneOptions(**SMALL), progress=False, video=True)
    scene = read_scene(tmp_path / "s")
    assert len(scene) == 12 and scene.fps == 25.0 and len(scene.cameras) == 3
    assert torch.allclose(scene.poses, motion.poses)
    assert scene.joints.shape == (12, 37, 3) and scene.blocking() is None and scene.dynamic(0) is None
    assert (tmp_path / "s" / "contact_sheet.png").stat().st_size > 1000
    assert len(list((tmp_path / "s" / "preview").iterdir())) == 3
    err = _ground_truth_errors(scene)
    assert int(err.abs().sum()) == 0
    assert all(int(m.sum()) > 50 for m in scene.foreground(5))
    with pytest.raises(IndexError):
        scene.foreground(12)


def test_resampling():
    assert len(resample_times(121, 120.0, 25.0)) == 26
    pos = np.arange(121.0)[:, None, None] * np.ones((1, 2, 3))     # linear in time
    out = resample_positions(pos, 120.0, 25.0)
    assert np.allclose(out[:, 0, 0], np.arange(26) * 4.8)
    poses = torch.zeros(3, 87, dtype=torch.float64)
    poses[:, 3] = torch.tensor([3.0, -3.1, -2.9])          # pelvis turning through +-pi
    mid = float(resample_poses(poses, 2.0, 4.0)[1, 3])
    # the short way from 3.0 to -3.1 passes through pi: halfway is 3.0 + (2 pi - 6.1) / 2
    assert mid == pytest.approx(3.0 + (2 * np.pi - 6.1) / 2)
    with pytest.raises(InputError):
        resample_times(10, 0.0, 25.0)


def test_realism_controls(tmp_path):
    motion = builtin_scene_motion(6)
    clean = read_scene(write_scene(tmp_path / "clean", motion, SceneOptions(**SMALL), progress=False))
    noisy_opts = SceneOptions(**SMALL, noise=SegmentationNoise(jitter_px=1.0, holes=3, blobs=2, shadows=True),
                              seed=3)
    noisy = read_scene(write_scene(tmp_path / "noisy", motion, noisy_opts, progress=False))
    a, b = clean.foreground(2), noisy.foreground(2)
    assert sum(int((x ^ y).sum()) for x, y in zip(a, b)) > 30
    again = read_scene(write_scene(tmp_path / "again", motion, noisy_opts, progress=False))
    assert all(np.array_equal(x, y) for x, y in zip(b, again.foreground(2)))     # seeded
    occ = SceneOptions(**SMALL, occluders=(default_occluder(),), dynamic_objects=tuple(default_dynamic_objects(1)),
                       length_error_pct=5.0, scale_error_pct=-4.0)
    s = read_scene(write_scene(tmp_path / "occ", motion, occ, progress=False))
    block, dyn = s.blocking(), s.dynamic(4)
    assert block is not None and all(0 < int((~m).sum()) < m.size for m in block)
    assert all(not (d & ~f).any() for d, f in zip(dyn, s.foreground(4)))
    assert sum(int(d.sum()) for d in dyn) > 0
    # the background plate holds the objects where they stood at frame 0: nothing has moved yet
    assert sum(int(d.sum()) for d in s.dynamic(0)) == 0
    # the occluder hides the legs in camera 1 (it stands between camera and subject)
    assert int((s.foreground(0)[0] & ~block[0]).sum()) < int((clean.foreground(0)[0] & ~block[0]).sum())
    nz = s.render_lengths != 0
    ratio = (s.tracking_lengths[nz] / s.render_lengths[nz]).numpy()
    assert np.allclose(np.abs(ratio - 1), 0.05) and s.tracking_scale == pytest.approx(0.96)


def test_a_doors_closed_position_is_marked_in_the_blocking_layer(tmp_path):
    """A door stands in the background plate where a user would mark the cupboard as a
    candidate occluder: its closed position is I_B (unless ``mark_doors=False``); a moving box
    is not furniture and is not marked."""
    motion = builtin_scene_motion(3)
    door = default_door()
    s = read_scene(write_scene(tmp_path / "door", motion, SceneOptions(**SMALL, dynamic_objects=(door,)),
                               progress=False, sheet=False))
    regions = [door.at(0.0).region(c) for c in s.cameras]
    assert sum(int(r.sum()) for r in regions) > 100
    assert all(np.array_equal(b, ~r) for b, r in zip(s.blocking(), regions))
    unmarked = SceneOptions(**SMALL, dynamic_objects=(door,), mark_doors=False)
    assert read_scene(write_scene(tmp_path / "unmarked", motion, unmarked, progress=False, sheet=False)).blocking() is None
    box = SceneOptions(**SMALL, dynamic_objects=tuple(default_dynamic_objects(1)))
    assert read_scene(write_scene(tmp_path / "box", motion, box, progress=False, sheet=False)).blocking() is None


def test_resume_and_bad_scenes(tmp_path):
    motion = builtin_scene_motion(5)
    root = write_scene(tmp_path / "s", motion, SceneOptions(**SMALL), progress=False, sheet=False)
    first = read_scene(root).foreground(3)
    (root / "masks" / "cam2" / frame_name(3)).unlink()
    meta = json.loads((root / "scene.json").read_text())
    (root / "scene.json").write_text(json.dumps({**meta, "complete": False}))
    with pytest.raises(FormatError, match="resume"):
        read_scene(root)
    write_scene(root, motion, SceneOptions(**SMALL), resume=True, progress=False, sheet=False)
    assert all(np.array_equal(x, y) for x, y in zip(first, read_scene(root).foreground(3)))
    # a scene interrupted before the rig's radius was an option (always 4 m) resumes at 4 m only
    options = {k: v for k, v in meta["options"].items() if k != "radius"}
    (root / "scene.json").write_text(json.dumps({**meta, "options": options, "complete": False}))
    with pytest.raises(InputError, match="same motion and options"):
        write_scene(root, motion, SceneOptions(**SMALL, radius=5.0), resume=True, progress=False, sheet=False)
    write_scene(root, motion, SceneOptions(**SMALL), resume=True, progress=False, sheet=False)
    with pytest.raises(InputError, match="same motion and options"):
        write_scene(root, motion, SceneOptions(size=(64, 48)), resume=True, progress=False)
    with pytest.raises(FormatError, match="scene.json missing"):
        read_scene(tmp_path)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "file.txt").write_text("x")
    with pytest.raises(InputError, match="not a scene folder"):
        write_scene(tmp_path / "other", motion, SceneOptions(**SMALL), progress=False)
    with pytest.raises(InputError, match="rig"):
        SceneOptions(rig="dome")


def test_scene_from_real_mocap(tmp_path):
    amc = data_file("cmu", "13_29.amc")
    from torchmocap.sim.motion import mocap_motion
    motion = mocap_motion(amc, fps=25.0, duration=0.6, progress=False, shape_iters=150, pose_iters=100)
    assert isinstance(motion, Motion) and len(motion.poses) == 15 and "13_29.amc" in motion.source
    scene = read_scene(write_scene(tmp_path / "cmu", motion, SceneOptions(rig="ceiling", cameras=4, size=(128, 96)),
                                   progress=False, sheet=False))
    err = _ground_truth_errors(scene)
    assert int(err.abs().sum()) == 0
    assert sum(int(m.sum()) for m in scene.foreground(7)) > 200


def test_scene_cli(tmp_path, capsys):
    assert main(["scene", str(tmp_path / "c"), "--frames", "4", "--size", "80x60", "--shadows",
                 "--occluder", "--no-sheet"]) == 0
    assert "4 frames" in capsys.readouterr().out
    assert main(["scene", str(tmp_path / "d"), "--size", "80by60"]) == 2
    assert "384x288" in capsys.readouterr().err


def test_a_motion_that_leaves_the_rig_is_counted_and_can_be_centred(tmp_path, capsys):
    """scene.json counts per camera the frames with a joint outside the image; a motion moved
    3 m towards the first camera (1 m in front of it) leaves its image in every frame, and
    centring its path brings it back into every view; the command warns and offers --centre."""
    motion = builtin_scene_motion(6)
    poses = motion.poses.clone()
    poses[:, 1] += 3.0
    far = Motion(poses, motion.lengths, motion.fps, "far")

    def out_of_view(m, name):
        write_scene(tmp_path / name, m, SceneOptions(**SMALL), progress=False, sheet=False)
        return json.loads((tmp_path / name / "scene.json").read_text())["frames_out_of_view"]

    assert out_of_view(motion, "here") == {"cam1": 0, "cam2": 0, "cam3": 0}
    assert out_of_view(far, "far")["cam1"] == 6
    back = far.centred()
    xy = back.poses[:, :2]
    assert torch.allclose((xy.min(0).values + xy.max(0).values) / 2, torch.zeros(2, dtype=xy.dtype), atol=1e-6)
    assert "to centre its path" in back.source and torch.equal(back.poses[:, 2:], far.poses[:, 2:])
    assert out_of_view(back, "back") == {"cam1": 0, "cam2": 0, "cam3": 0}
    assert main(["scene", str(tmp_path / "cli"), "--frames", "4", "--size", "80x60", "--no-sheet", "--centre"]) == 0
    out = capsys.readouterr().out
    assert "to centre its path in the rig" in out and "warning" not in out


def test_the_rig_radius_is_fitted_to_keep_a_long_path_in_view(tmp_path, capsys):
    """A motion carried 4 m along x leaves some camera's image at the default 4 m radius;
    fitting_radius finds the smallest radius (0.5 m steps) at which every joint stays in every
    image, the step below does not; it names the problem where no radius up to the last does,
    and refuses a ceiling rig; the scene command reports the fitted distance."""
    motion = builtin_scene_motion(8)
    poses = motion.poses.clone()
    poses[:, 0] += torch.linspace(-2.0, 2.0, 8, dtype=poses.dtype)
    joints = BodyModel(lengths=motion.lengths)(poses).joints.numpy()
    opts = SceneOptions(**SMALL)
    assert any(frames_out_of_view(opts.make_cameras(), joints).values())
    r = fitting_radius(opts, joints)
    assert r > 4.0
    fits = [not any(frames_out_of_view(SceneOptions(**SMALL, radius=x).make_cameras(), joints).values())
            for x in (r - 0.5, r)]
    assert fits == [False, True]
    with pytest.raises(InputError, match="no circle rig up to 4.5 m"):
        fitting_radius(opts, joints, radii=[4.0, 4.5])
    with pytest.raises(InputError, match="ceiling"):
        fitting_radius(SceneOptions(rig="ceiling", cameras=4, **SMALL), joints)
    with pytest.raises(InputError, match="radius"):
        SceneOptions(radius=0.0)
    assert main(["scene", str(tmp_path / "cli"), "--frames", "4", "--size", "80x60", "--no-sheet",
                 "--radius", "fit"]) == 0
    out = capsys.readouterr().out
    assert "stand 4 m from the rig's centre" in out and "warning" not in out
    assert json.loads((tmp_path / "cli" / "scene.json").read_text())["options"]["radius"] == 4.0
    with pytest.raises(SystemExit):
        main(["scene", str(tmp_path / "bad"), "--radius", "near"])
    assert "'fit'" in capsys.readouterr().err


def test_a_scene_of_two_people(tmp_path):
    """A second person (another body, placed elsewhere) is drawn into the masks and, in other
    clothes, into the colour images, with its own ground truth; person indices are checked."""
    from torchmocap.body import BodyModel
    model = BodyModel()
    first = builtin_scene_motion(4)
    poses = first.poses.clone()
    poses[:, 0] += 1.0
    lengths = model.lengths * 0.9
    second = Motion(poses, lengths, first.fps, "built-in, 1 m to the side")
    s = read_scene(write_scene(tmp_path / "two", first, SceneOptions(**SMALL, colour=True), others=(second,),
                               progress=False, sheet=False))
    one = read_scene(write_scene(tmp_path / "one", first, SceneOptions(**SMALL, colour=True), progress=False,
                                 sheet=False))
    assert s.people == 2 and one.people == 1
    p1 = s.person(1)
    assert torch.allclose(p1.poses, poses.to(p1.poses.dtype)) and torch.allclose(p1.render_lengths, lengths.to(p1.render_lengths.dtype))
    assert torch.equal(s.person(0).poses, s.poses)
    more = sum(int((a & ~b).sum()) for a, b in zip(s.foreground(2), one.foreground(2)))
    assert more > 50 and all(not (b & ~a).any() for a, b in zip(s.foreground(2), one.foreground(2)))
    red = [(img[..., 0].astype(int) - img[..., 2] > 80) & f for img, f in zip(s.images(2), s.foreground(2))]
    assert sum(int(r.sum()) for r in red) > 20                  # the second person's red shirt
    with pytest.raises(InputError, match="person 2"):
        s.person(2)
    with pytest.raises(InputError, match="frames"):
        write_scene(tmp_path / "bad", first, SceneOptions(**SMALL), others=(builtin_scene_motion(3),), progress=False)
