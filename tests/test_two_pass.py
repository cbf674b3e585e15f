"""Two-pass tracking: the merge rule on hand-made tracks, backward runs, and a two-pass run that
writes both passes and resumes to the uninterrupted result."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import interrupted_run
from torchmocap.body import BodyModel
from torchmocap.errors import InputError
from torchmocap.sim.motion import Motion, builtin_motion
from torchmocap.sim.scene import SceneOptions, write_scene
from torchmocap.track.run import TrackOptions, track
from torchmocap.track.two_pass import disagreements, merge_rows, smoothest_path


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """8 frames of the built-in motion restricted to the tracking set, 3 cameras, 192x144."""
    model = BodyModel()
    root = tmp_path_factory.mktemp("scene") / "s"
    motion = Motion(builtin_motion(model, 8), model.lengths, 25.0, "built-in").restricted("tracking")
    write_scene(root, motion, SceneOptions(size=(192, 144)), sheet=False, progress=False)
    return root


def _walk(frames: int = 20) -> np.ndarray:
    """``(T, 3, 3)`` three joints moving at constant velocity (no acceleration)."""
    t = np.arange(frames, dtype=float)[:, None, None]
    return np.array([[0.0, 0, 1], [0.2, 0, 1], [0, 0, 0.5]])[None] + 0.03 * t * np.array([1.0, 0.5, 0])


def roughness(joints: np.ndarray) -> np.ndarray:
    """The reference cost of a path, frame by frame: ``(T,)`` the largest joint acceleration
    ``|j(t+1) - 2 j(t) + j(t-1)|`` of ``joints (T, J, 3)``, 0 at the first and last frame."""
    out = np.zeros(len(joints))
    for t in range(1, len(joints) - 1):
        out[t] = max(np.linalg.norm(joints[t + 1, j] - 2 * joints[t, j] + joints[t - 1, j])
                     for j in range(joints.shape[1]))
    return out


def test_roughness_is_the_largest_joint_acceleration():
    j = _walk(6)
    assert np.allclose(roughness(j), 0)
    j[3, 1] += [0, 0.3, 0.4]                     # one joint 0.5 m off in one frame
    r = roughness(j)
    assert np.allclose(r, [0, 0, 0.5, 1.0, 0.5, 0])


def test_disagreements_are_widened_joined_and_clipped():
    a = _walk(20)
    b = a.copy()
    b[[5, 6, 9, 19], 2] += [0.06, 0, 0]         # over 50 mm at 5, 6, 9 and the last frame
    b[12, 2] += [0.04, 0, 0]                    # under the threshold
    assert disagreements(a, b) == [(4, 11), (18, 20)]
    assert disagreements(a, b, pad=0) == [(5, 7), (9, 10), (19, 20)]
    assert disagreements(a, b, threshold=0.1) == []


def test_the_smoothest_path_is_that_of_an_exhaustive_search():
    """Against the obvious reference: every one of the K^T paths scored."""
    import itertools
    rng = np.random.default_rng(3)
    for k, n in ((2, 7), (3, 5), (2, 3)):
        tracks = _walk(n)[None] + rng.normal(0, 0.05, (k, n, 3, 3))
        cost = {p: roughness(tracks[list(p), np.arange(n)]).sum() for p in itertools.product(range(k), repeat=n)}
        path = smoothest_path(tracks)
        assert np.isclose(cost[tuple(path)], min(cost.values()))
        allowed = rng.random((k, n)) < 0.5
        allowed[0] = True
        path = smoothest_path(tracks, allowed)
        assert allowed[path, np.arange(n)].all()
        assert np.isclose(cost[tuple(path)], min(c for p, c in cost.items() if allowed[list(p), np.arange(n)].all()))
    assert smoothest_path(np.stack([_walk(9)] * 2)).tolist() == [0] * 9          # a tie keeps the forward pass
    assert smoothest_path(np.stack([_walk(2)] * 2)).tolist() == [0, 0]


def test_the_merge_leaves_a_pass_where_it_jumps():
    truth = _walk(20)
    lost = truth.copy()
    lost[8:11, 1] += [0, 0.25, 0]               # a limb off for three frames, jumping in and out
    assert smoothest_path(np.stack([truth, lost])).tolist() == [0] * 20
    assert smoothest_path(np.stack([lost, truth])).tolist() == [int(8 <= t < 11) for t in range(20)]
    drift = truth.copy()
    drift[8:, 1] += 0.02 * np.arange(12)[:, None] * np.array([0, 1.0, 0])   # off from frame 11, smoothly
    jumpy = truth.copy()
    jumpy[13:16, 0] += [0.25, 0, 0]
    path = smoothest_path(np.stack([jumpy, drift]))
    assert path[13:16].tolist() == [1, 1, 1] and path[:8].tolist() == [0] * 8


def test_merged_rows_take_both_passes_cost_and_flag_the_backward_frames():
    fw = [{"frame": t, "pose": [t], "reduced": [t], "evaluations": 10, "seconds": 0.5, "flags": [],
           "shape_error": 1} for t in range(3)]
    bw = [{"frame": t, "pose": [-t], "reduced": [-t], "evaluations": 7, "seconds": 0.25, "flags": ["retried"],
           "shape_error": 2} for t in reversed(range(3))]
    rows = merge_rows(fw, bw, np.array([False, True, False]))
    assert [r["pose"] for r in rows] == [[0], [-1], [2]]
    assert [r["flags"] for r in rows] == [[], ["retried", "backward"], []]
    assert all(r["evaluations"] == 17 and r["seconds"] == 0.75 for r in rows)
    assert fw[1]["flags"] == [] and bw[1]["flags"] == ["retried"]               # inputs untouched
    with pytest.raises(ValueError):
        merge_rows(fw, bw[:2], np.zeros(3, bool))


def test_a_reverse_run_tracks_from_the_last_frame_back(scene, tmp_path):
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, start=2, stop=7, reverse=True)
    res = track(scene, tmp_path / "r", opts, progress=False)
    assert res.frames == 5
    frames = [json.loads(line)["frame"] for line in (tmp_path / "r" / "frames.jsonl").read_text().splitlines()]
    assert frames == [6, 5, 4, 3, 2]
    errors = np.loadtxt(tmp_path / "r" / "errors.csv", delimiter=",", skiprows=1)
    assert errors[:, 0].tolist() == [2, 3, 4, 5, 6]                  # the exports in frame order
    assert errors[-1, 2] < 30                                        # started from the truth of frame 6
    assert len(np.load(tmp_path / "r" / "poses.npz")["poses"]) == 5


def test_a_two_pass_run_writes_both_passes_and_resumes_exactly(scene, tmp_path, monkeypatch):
    opts = TrackOptions(preset="bihs_fast", particles_scale=0.3, stop=6, two_pass=True)
    full = track(scene, tmp_path / "full", opts, progress=False)
    out = tmp_path / "full"
    info = json.loads((out / "summary.json").read_text())["two_pass"]
    assert info["finished"] and full.two_pass == info
    assert (out / "backward" / "errors.csv").exists() and (out / "backward_init.npz").exists()
    assert json.loads((out / "backward" / "track.json").read_text())["options"]["reverse"] is True
    one = json.loads((out / "frames.jsonl").read_text().splitlines()[0])
    back = [json.loads(line) for line in (out / "backward" / "frames.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in back] == [5, 4, 3, 2, 1, 0]
    stats = (out / "stats.csv").read_text().splitlines()[1:]
    assert len(stats) == 6 and sum("backward" in s for s in stats) == info["backward_frames"]
    assert int(stats[0].split(",")[1]) == one["evaluations"] + back[-1]["evaluations"]
    assert full.flagged == 0                                    # the pass a frame came from is no flag

    interrupted_run(monkeypatch, scene, tmp_path / "cut", opts, at_call=9)          # in the backward pass
    cut = tmp_path / "cut"
    assert json.loads((cut / "summary.json").read_text())["two_pass"] == {"finished": False}
    assert len((cut / "backward" / "frames.jsonl").read_text().splitlines()) == 2
    res = track(scene, cut, opts, resume=True, progress=False)
    assert res.two_pass == info
    assert np.array_equal(np.load(out / "poses.npz")["poses"], np.load(cut / "poses.npz")["poses"])


def test_two_pass_refuses_motion_models(scene, tmp_path):
    for bad in (dict(learn=True), dict(two_pass=True, reverse=True)):
        with pytest.raises(InputError, match="two.pass"):
            track(scene, tmp_path / "x", TrackOptions(preset="bihs_fast", stop=2, **{"two_pass": True, **bad}),
                  progress=False)
