"""HLS bitmask colours, the per-triangle appearance model, the layered environment model
(thesis 5.1-5.2) and `track --environment`."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from torchmocap.body.outer import OuterShape
from torchmocap.errors import FormatError, InputError
from torchmocap.io.scene import read_scene
from torchmocap.observe.appearance import AppearanceModel
from torchmocap.observe.colour import (BINS, all_colour_bits, colour_bits, dilations, format_bits, hls_bins,
                                       interval_bits, is_similar, similar_lut, voxel_index)
from torchmocap.observe.layers import environment_layers
from torchmocap.sim.motion import Motion, builtin_motion
from torchmocap.sim.objects import SwingingDoor
from torchmocap.sim.scene import SceneOptions, write_scene
from torchmocap.track.run import TrackOptions, track
from torchmocap.track.tracker import Tracker


def test_table_5_1_examples():
    # a bright red, luminance 132 (mid-bin: OpenCV's 8-bit HLS rounds by +-1 differently on
    # different CPUs; pure red's luminance 127.5 sits on the bin edge): hue 0, bins 16 and 31
    red = hls_bins(np.array([[255, 9, 9]], np.uint8))[0]
    assert red.tolist() == [0, 16, 31]
    h, l, s = colour_bits(red[None])[0]
    assert format_bits(h) == "0" * 31 + "1" and format_bits(s) == "1" + "0" * 31
    assert format_bits(l) == "0" * 15 + "1" + "0" * 16
    dark = hls_bins(np.array([[20, 0, 0]], np.uint8))[0]  # luminance 10: almost black
    assert dark[1] == 1
    h, l, s = colour_bits(dark[None])[0]
    assert h == 0xFFFFFFFF and s == 0xFFFFFFFF and format_bits(l) == "0" * 30 + "10"
    # grey: hue means nothing at zero saturation
    assert colour_bits(hls_bins(np.array([[128, 128, 128]], np.uint8)))[0, 0] == 0xFFFFFFFF
    # dilation only grows towards the extremes
    dh, ds = dilations(np.arange(BINS), np.full(BINS, 31))
    assert dh[15] == 0 and ds[15] == 0 and dh[0] == 16 and ds[31] == 31
    assert (np.diff(dh[:16]) <= 0).all() and (np.diff(ds[16:]) >= 0).all()


def test_interval_bits_wrap_and_clip():
    assert interval_bits(-2, 1, circular=True) == (0b11 | (0b11 << 30))
    assert interval_bits(-2, 1) == 0b11
    assert interval_bits(30, 40) == (0b11 << 30)
    assert interval_bits(3, 40, circular=True) == 0xFFFFFFFF


def _overlap(a, b, c, d, circular):
    """Brute force: do the bin sets [a, b] and [c, d] share a bin?"""
    sa = {x % BINS for x in range(a, b + 1)} if circular else {x for x in range(a, b + 1) if 0 <= x < BINS}
    sc = {x % BINS for x in range(c, d + 1)} if circular else {x for x in range(c, d + 1) if 0 <= x < BINS}
    return bool(sa & sc)


def test_is_similar_against_interval_oracle():
    rng = np.random.default_rng(0)
    bins = rng.integers(0, BINS, (400, 3))
    c = colour_bits(bins)
    dh, ds = dilations(bins[:, 1], bins[:, 2])
    centre = rng.integers(0, BINS, (400, 3))
    half = rng.integers(0, 6, (400, 3))
    d = np.stack([interval_bits(centre[:, 0] - half[:, 0], centre[:, 0] + half[:, 0], circular=True),
                  interval_bits(centre[:, 1] - half[:, 1], centre[:, 1] + half[:, 1]),
                  interval_bits(centre[:, 2] - half[:, 2], centre[:, 2] + half[:, 2])], -1)
    got = is_similar(c, d)
    for i in range(400):
        want = (_overlap(bins[i, 0] - dh[i], bins[i, 0] + dh[i], centre[i, 0] - half[i, 0],
                         centre[i, 0] + half[i, 0], True)
                and _overlap(bins[i, 1], bins[i, 1], centre[i, 1] - half[i, 1], centre[i, 1] + half[i, 1], False)
                and _overlap(bins[i, 2] - ds[i], bins[i, 2] + ds[i], centre[i, 2] - half[i, 2],
                             centre[i, 2] + half[i, 2], False))
        assert got[i] == want, i
    assert got.any() and not got.all()


def test_similar_lut_is_the_per_voxel_test():
    d = np.array([[interval_bits(30, 33, circular=True), interval_bits(10, 12), interval_bits(14, 18)],
                  [interval_bits(8, 9, circular=True), interval_bits(20, 21), interval_bits(2, 3)],
                  [0, interval_bits(0, 31), interval_bits(0, 31)]], np.uint32)   # empty hue: matches nothing
    lut = similar_lut(d, chunk=1)
    c = all_colour_bits()
    brute = is_similar(c[:, None, :], d[None]).any(1)
    assert np.array_equal(lut, brute) and 0 < lut.sum() < lut.size
    g = np.array([[31, 11, 16], [8, 20, 2]])
    assert lut[voxel_index(g)].all()


@pytest.fixture(scope="module")
def colour_scene(tmp_path_factory):
    """10 frames of the built-in motion (tracking set), 3 cameras at 192x144 in colour, a door
    beside the subject that opens between frames 2 and 6."""
    from torchmocap.body import BodyModel
    model = BodyModel()
    door = SwingingDoor(hinge=(0.7, -0.4), width=0.5, height=1.2, bottom=0.5, closed=np.pi / 2, opened=2.9,
                        start=2 / 25, end=6 / 25)
    motion = Motion(builtin_motion(model, 10), model.lengths, 25.0, "built-in").restricted("tracking")
    root = tmp_path_factory.mktemp("colour") / "s"
    write_scene(root, motion, SceneOptions(size=(192, 144), colour=True, dynamic_objects=(door,)),
                sheet=False, progress=False)
    return root


def _learned(scene_path, frame=0):
    from torchmocap.body import BodyModel
    d = read_scene(scene_path)
    model = BodyModel(lengths=d.tracking_lengths)
    am = AppearanceModel(model, OuterShape(model.tables).primitives(model.lengths, d.tracking_scale))
    am.observe(d.poses[frame], d.images(frame), d.cameras, d.foreground(frame))
    return d, am


def test_appearance_mask_keeps_the_body_and_drops_the_door(colour_scene):
    d, am = _learned(colour_scene)
    assert am.observed > 50
    for t in (0, 8):
        fg, dyn, imgs = d.foreground(t), d.dynamic(t), d.images(t)
        body = sum(int((f & ~y).sum()) for f, y in zip(fg, dyn))
        kept = sum(int((am.human_mask(i) & f & ~y).sum()) for i, f, y in zip(imgs, fg, dyn))
        room = sum(int((am.human_mask(i) & ~f).sum()) for i, f in zip(imgs, fg))
        assert kept > 0.95 * body
        assert room < 0.02 * sum(f.size for f in fg)
    door = sum(int(y.sum()) for y in d.dynamic(8))
    leak = sum(int((am.human_mask(i) & y).sum()) for i, y in zip(d.images(8), d.dynamic(8)))
    assert door > 500 and leak < 0.1 * door
    assert sum(int(y.sum()) for y in d.dynamic(0)) == 0      # the door is in the plate until it moves


def test_mixed_and_untypical_triangles_are_left_out(colour_scene):
    d, am = _learned(colour_scene)
    before = am.observed
    parts = am.face_parts
    f = int(np.nonzero((am.distributions() != 0).all(1) & (np.bincount(parts)[parts] > 20))[0][0])
    # a triangle whose samples are of two colours (luminance 4 and 28) stops counting
    am.sums[f] = [4, 4, 0, 2 * 4 + 2 * 28, 2 * 16 + 2 * 784, 20, 100]
    assert not (am.distributions()[f] != 0).all() and am.observed == before - 1
    # a clean triangle of a colour its part does not have is an outlier of the part
    mean = am.statistics()[0][f]
    am.sums[f] = [10, 10, 0, 10 * 31, 10 * 31 ** 2, 10 * mean[2], 10 * mean[2] ** 2]
    assert not (am.distributions()[f] != 0).all()


def test_refinement_only_refines(colour_scene):
    d, am = _learned(colour_scene)
    counted = (am.distributions() != 0).all(1)
    tri, hls = am.samples(d.poses[4], d.images(4), d.cameras, d.foreground(4))
    far = hls.copy()
    far[:, 1] = np.where(far[:, 1] > 15, 0, 31)                 # every sample far from its triangle
    assert not am._accept(tri, far, refine=True).any()
    ok = am._accept(tri, hls, refine=True)
    assert ok.any() and counted[tri[ok]].all()                  # new triangles learn nothing
    assert am._accept(tri, far, refine=False)[am.sums[tri, 0] < am.settings.gate_after].all()


def test_appearance_files(colour_scene, tmp_path):
    d, am = _learned(colour_scene)
    am.save(tmp_path / "a.npz", 7)
    _, other = _learned(colour_scene, frame=5)
    assert other.load(tmp_path / "a.npz") == 7 and np.array_equal(other.sums, am.sums)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="bad.npz"):
        am.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "small.npz", format="torchmocap-appearance", sums=np.zeros((5, 7)), frame=0)
    with pytest.raises(FormatError, match="triangles"):
        am.load(tmp_path / "small.npz")
    from torchmocap.body import BodyModel
    empty = AppearanceModel(BodyModel(), OuterShape(BodyModel().tables).primitives(BodyModel().lengths))
    with pytest.raises(InputError, match="no samples"):
        empty.human_mask(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="uint8 RGB"):
        am.observe(d.poses[0], [np.zeros((3, 3))] * 3, d.cameras)


def test_layer_equations_5_7_to_5_9():
    f = np.array([[1, 1, 1, 0, 0]], bool)         # foreground: a person (cols 0-1), an object (col 2)
    h = np.array([[1, 1, 0, 0, 1]], bool)         # human-looking colours (col 4: background)
    b = np.array([[1, 0, 1, 1, 0]], bool)         # a table marked over cols 1 and 4
    (f2,), (b2,) = environment_layers([f], [h], [b])
    assert f2.tolist() == [[1, 1, 0, 0, 0]]       # 5.7: the object is not human
    assert b2.tolist() == [[1, 1, 0, 1, 0]]       # 5.8 blocks the object, 5.9 unblocks the arm over the table
    (_,), (b3,) = environment_layers([f], [h], [b], occluded_occluders=False)
    assert b3.tolist() == [[1, 0, 0, 1, 0]]
    (f4,), (b4,) = environment_layers([f], [h])   # no static layer
    assert b4.tolist() == [[1, 1, 0, 1, 1]]
    with pytest.raises(InputError, match="appearance masks"):
        environment_layers([f, f], [h])


@pytest.mark.parametrize("extra, crash_at, learned_at", [
    ({}, 6, 3),
    ({"complete_foreground": 3, "learn": True}, 6, 3),
    ({"complete_foreground": 3, "learn": True, "init": "default"}, 2, 0)], ids=["plain", "completion", "rough-start"])
def test_track_with_the_environment_model_resumes_exactly(colour_scene, tmp_path, monkeypatch, extra, crash_at,
                                                          learned_at):
    """Also with foreground completion and a motion graph learning online, whose no-motion
    test compares each frame's foreground, completed, with the frame before; and from the
    rough default start, where the first frame is tracked before the appearance model learns
    (so its foreground is not filtered), cut right after it."""
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=8, environment=True, appearance_refresh=3,
                        **extra)
    original = Tracker.track
    seen = {}                           # frame -> the previous frame's foreground the tracker holds

    def record(store):
        def track_frame(self, frame, *a, **k):
            prev = getattr(self, "_previous_fg", None)
            store[frame] = None if prev is None else [m.copy() for m in prev]
            return original(self, frame, *a, **k)
        return track_frame

    monkeypatch.setattr(Tracker, "track", record(seen))
    full = track(colour_scene, tmp_path / "full", opts, progress=False)
    monkeypatch.setattr(Tracker, "track", original)
    assert full.frames == 8 and (tmp_path / "full" / "appearance.npz").exists()
    if "init" not in extra:
        assert full.errors["mean"] < 60
    calls = {"n": 0}

    def crash(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == crash_at:
            raise KeyboardInterrupt
        return original(self, *a, **k)

    monkeypatch.setattr(Tracker, "track", crash)
    with pytest.raises(KeyboardInterrupt):
        track(colour_scene, tmp_path / "cut", opts, progress=False)
    monkeypatch.setattr(Tracker, "track", original)
    assert int(np.load(tmp_path / "cut" / "appearance.npz")["frame"]) == learned_at
    resumed = {}
    monkeypatch.setattr(Tracker, "track", record(resumed))
    track(colour_scene, tmp_path / "cut", opts, resume=True, progress=False)
    monkeypatch.setattr(Tracker, "track", original)
    first = crash_at - 1                # the first frame tracked after the cut
    if seen[first] is not None:         # runs with a motion model keep it for the no-motion test
        assert all(np.array_equal(x, y) for x, y in zip(seen[first], resumed[first]))
    a = np.load(tmp_path / "full" / "poses.npz")["poses"]
    assert np.array_equal(a, np.load(tmp_path / "cut" / "poses.npz")["poses"])
    assert json.loads((tmp_path / "full" / "track.json").read_text())["options"]["environment"]


def test_environment_needs_colour_images(tmp_path):
    from torchmocap.body import BodyModel
    model = BodyModel()
    motion = Motion(builtin_motion(model, 2), model.lengths, 25.0, "built-in").restricted("tracking")
    root = write_scene(tmp_path / "s", motion, SceneOptions(size=(96, 72)), sheet=False, progress=False)
    with pytest.raises(InputError, match="colour images"):
        track(root, tmp_path / "out", TrackOptions(preset="bihs_fast", environment=True), progress=False)
    with pytest.raises(InputError, match="needs --environment"):
        track(root, tmp_path / "out", TrackOptions(preset="bihs_fast", complete_foreground=4), progress=False)


def test_colour_counts_kernel_matches_the_oracle(colour_scene):
    from torchmocap.render.colour import colour_counts, colour_counts_reference
    from torchmocap.render.conics import CameraMatrices, posed_ellipsoids
    d, am = _learned(colour_scene)
    model = am.model
    head = [e for e, p in enumerate(am.ellipsoids.parts.tolist()) if model.tables.part_names[p] == "KO"]
    surface = am.surface_colours(head)
    assert (surface.tables != 0).all(-1).mean() > 0.15           # the seen side of the head has colours
    poses = d.poses[3:4].repeat(5, 1).double()
    poses[1:, 3] += torch.linspace(-1.0, 1.0, 4, dtype=torch.float64)   # turned about the vertical
    centres, axes = posed_ellipsoids(model(poses), am.ellipsoids.subset([model.tables.part_names.index("KO")]))
    m = CameraMatrices.from_cameras(d.cameras)
    imgs = d.images(3)
    H, W = imgs[0].shape[:2]
    bits = np.stack([am.test_colours(i) for i in imgs])
    block = np.ones((len(imgs), H, W), bool)
    block[0, :, : W // 2] = False
    for stride in (2, 1):
        args = (centres.numpy(), axes.numpy(), m.KR, m.Kt, m.sizes, bits, block, surface, stride)
        got, want = colour_counts(*args), colour_counts_reference(*args)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    proj, sim = got
    assert proj[0].sum() > 50
    e_a = 1 - sim.sum(1) / proj.sum(1)
    assert e_a[0] < 0.25 and e_a[0] < min(e_a[1], e_a[4])         # better than turned by 1 rad


def test_colour_term_weighs_head_stages_and_eq_5_4(colour_scene):
    from torchmocap.body.pose import PoseSpace, load_dof_set
    from torchmocap.track.config import load_sampler
    from torchmocap.track.environment import ColourTerm
    from torchmocap.track.sampler import Sampler
    d, am = _learned(colour_scene)
    model = am.model
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    tracker = Tracker(d.cameras, model, space, load_sampler("bihs_fast", space), d.fps, d.poses[0].double())
    ct = ColourTerm(am, tracker.renderer, tracker.fk, space)
    head = [i for i, n in enumerate(space.names) if n.startswith("HS.")]
    assert ct.applies(None, head) and ct.applies(None, [0] + head)
    assert not ct.applies(None, [0, 1, 2]) and not ct.applies(None, ()) and not ct.applies(None, None)
    assert not ct.applies((0, 1), head)                         # the head is not drawn
    e = ct.combine(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.5, 0.1, 0.9]))
    assert torch.allclose(e, torch.tensor([0.15, 0.35, 1.0], dtype=torch.float64))   # 1 - (0.7 w_s + 0.3 w_a)
    # a batch-relative score function is told each stage's parameters, and merged branches are
    # re-scored with none
    calls = []

    def score(x, parts, params=None):
        calls.append(params)
        return torch.rand(len(x), dtype=torch.float64)
    score.batch_relative = True
    sampler = Sampler(load_sampler("bihs_fast", space), space, model.parents.tolist(), tracker.sampler.sigma)
    from torchmocap.track.particles import ParticleSet
    sampler.step(ParticleSet.uniform(space.from_full(d.poses[:1].double())), score, torch.Generator().manual_seed(0))
    assert () in calls and any(c and set(head) <= set(c) for c in calls) and None not in calls


def _within(mask: np.ndarray, radius: float) -> np.ndarray:
    """Pixels within Euclidean ``radius`` of the mask, written out: the union of the mask
    shifted by every integer offset of length <= radius."""
    h, w = mask.shape
    r = int(radius)
    pad = np.pad(mask, r)
    out = np.zeros_like(mask)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy * dy + dx * dx <= radius * radius:
                out |= pad[r + dy:r + dy + h, r + dx:r + dx + w]
    return out


def test_foreground_completion_matches_the_oracle_and_finds_a_missed_limb(colour_scene):
    """`track --complete-foreground`: near each part of the pose, pixels of that part's colours
    join the foreground.  The fast path (look-up tables, distance transforms in boxes) against
    per-pixel bitmask tests and neighbourhoods written out; then a shank and foot that a background model
    took for background (a leg that stood still while it learned) are found again, without
    the room around them."""
    from torchmocap.render.silhouette import SilhouetteRenderer
    from torchmocap.track.environment import ForegroundCompletion
    d, am = _learned(colour_scene)
    t, margin = 8, 3
    pose = d.poses[t].double()
    comp = ForegroundCompletion(am, d.cameras, margin)
    added = comp.pixels(d.images(t), pose)

    renderer = SilhouetteRenderer(d.cameras, am.ellipsoids)
    kin = am.model(pose[None])
    dist, parts = am.distributions(), am.face_parts
    for c, (cam, img) in enumerate(zip(d.cameras, d.images(t))):
        w, h = cam.size
        bits = colour_bits(hls_bins(img).reshape(-1, 3), am.settings.luminance)
        body = _within(renderer.render(kin)[0, c, :h, :w].numpy(), margin)
        expect = np.zeros((h, w), bool)
        for p in np.unique(parts):
            counting = dist[parts == p][(dist[parts == p] != 0).all(1)]
            sil = renderer.render(kin, [int(p)])[0, c, :h, :w].numpy()
            if not len(counting) or not sil.any():
                continue
            match = is_similar(bits[:, None, :], counting[None]).any(1).reshape(h, w)
            ring = _within(sil, 4 * margin) & ~body
            if not ring.any() or match[ring].mean() > comp.ring_share:
                continue
            expect |= match & _within(sil, margin)
        assert np.array_equal(added[c], expect)

    names = am.model.tables.part_names
    leg = [names.index(n) for n in ("USL", "FUL")]
    body = renderer.render(kin)[0].numpy()
    lost = renderer.render(kin, leg)[0].numpy()
    missed = recovered = room = total = 0
    for c, (cam, f) in enumerate(zip(d.cameras, d.foreground(t))):
        w, h = cam.size
        gone = f & lost[c, :h, :w]
        missed += int(gone.sum())
        recovered += int((added[c] & gone).sum())
        room += int((added[c] & ~body[c, :h, :w]).sum())
        total += int(added[c].sum())
    assert missed > 300 and recovered > 0.9 * missed
    assert room < 0.02 * total
