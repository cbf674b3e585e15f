"""Neural snippet models: Lightning training on synthetic activities, checkpoint round trip and
bad checkpoints, and the shipped checkpoints load with the package alone."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from _activities import labelled_track

from torchmocap.body import BodyModel
from torchmocap.errors import FormatError
from torchmocap.motion.neural import load_checkpoint, newest_pose, next_pose_pairs, save_checkpoint
from torchmocap.motion.snippets import track_snippets
from training.modules import fit_mlp

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
CFG = {"hidden": [64], "dropout": 0.0, "learning_rate": 3e-3, "weight_decay": 0.0, "batch_size": 32, "epochs": 40, "seed": 0}


@pytest.fixture(scope="module")
def model():
    return BodyModel()


def test_next_pose_mlp_beats_standing_still(model, tmp_path):
    train, _ = labelled_track(model, [("step", 12, 0.0), ("wave", 12, 0.0), ("step", 8, 1.7), ("wave", 8, 2.3)])
    test, _ = labelled_track(model, [("step", 4, 1.0), ("wave", 4, 0.5)], heading=1.0)
    X, y = next_pose_pairs(train)
    Xt, yt = next_pose_pairs(test)
    assert X.shape[1] == 7 * 84 and y.shape[1] == 84
    mlp = fit_mlp("next_pose", X, y - newest_pose(X), 84, {**CFG, "epochs": 80})
    with torch.no_grad():
        pred = newest_pose(Xt) + mlp(torch.as_tensor(Xt)).numpy()

    def err(a):
        return np.linalg.norm((a - yt).reshape(len(yt), -1, 3), axis=-1).mean()
    assert err(pred) < 0.8 * err(newest_pose(Xt))
    save_checkpoint(tmp_path / "n.pt", mlp, "next_pose", {"note": "test"})
    back, kind, meta = load_checkpoint(tmp_path / "n.pt")
    assert kind == "next_pose" and meta == {"note": "test"}
    with torch.no_grad():
        assert torch.allclose(back(torch.as_tensor(Xt)), mlp(torch.as_tensor(Xt)))


def test_activity_mlp_learns_the_classes(model):
    train, lab = labelled_track(model, [("step", 6, 0.0), ("wave", 6, 0.0), ("step", 4, 1.0)])
    test, truth = labelled_track(model, [("wave", 4, 1.0), ("step", 4, 0.5)], heading=2.0)
    _, sn, fv = track_snippets(train)
    classes = ["step", "wave"]
    mlp = fit_mlp("activity", sn[fv], np.searchsorted(classes, lab), 2, CFG)
    _, sn_t, fv_t = track_snippets(test)
    with torch.no_grad():
        pred = np.array(classes)[mlp(torch.as_tensor(sn_t[fv_t])).argmax(1).numpy()]
    assert (pred == truth).mean() > 0.9


def test_bad_checkpoints_name_the_file(tmp_path):
    (tmp_path / "x.pt").write_bytes(b"garbage")
    with pytest.raises(FormatError, match="x.pt"):
        load_checkpoint(tmp_path / "x.pt")
    torch.save({"format": "something else"}, tmp_path / "y.pt")
    with pytest.raises(FormatError, match="expected"):
        load_checkpoint(tmp_path / "y.pt")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.parametrize("name, kind", [("next_pose_cmu13.pt", "next_pose"), ("activity_cmu13.pt", "activity")])
def test_shipped_checkpoints_load_and_run(name, kind):
    mlp, k, meta = load_checkpoint(CHECKPOINTS / name)
    assert k == kind and "metrics" in meta and (CHECKPOINTS / name).with_suffix(".md").exists()
    with torch.no_grad():
        out = mlp(torch.zeros(3, mlp.config["dim"]))
    assert out.shape == (3, 84 if kind == "next_pose" else len(meta["classes"]))
