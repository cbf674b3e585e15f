"""Shared fixtures.  Real data lives in ../shared/data (never copied into the repository)."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchmocap.body import BodyModel, PoseSpace, load_dof_set, load_tables

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def data_file(*parts: str) -> Path:
    """Path to a file of the shared real data, or skip the test with a clear message."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data {path} not available (see ../shared/data/README.md)")
    return path


@pytest.fixture(scope="session")
def tables():
    return load_tables()


@pytest.fixture(scope="session")
def model(tables):
    return BodyModel(tables)


@pytest.fixture(scope="session")
def spaces(tables):
    return {n: PoseSpace(tables, load_dof_set(tables, n))
            for n in ("full", "coupled", "tracking", "tracking_upright")}


def random_reduced(space: PoseSpace, n: int, seed: int = 0, dtype=torch.float64) -> torch.Tensor:
    """Uniform random reduced poses within the joint limits (translations in [-1, 1] m)."""
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, space.dim, generator=g, dtype=dtype)
    lo = torch.where(torch.isinf(space.lower), -1.0, space.lower).to(dtype)
    hi = torch.where(torch.isinf(space.upper), 1.0, space.upper).to(dtype)
    return lo + (hi - lo) * u


def interrupted_run(monkeypatch, scene, out, opts, at_call: int, run=None) -> None:
    """Run ``track`` (or ``run``) with Ctrl-C arriving at the ``at_call``-th frame (the
    ``at_call``-th call of :meth:`Tracker.track`)."""
    from torchmocap.track.run import track
    from torchmocap.track.tracker import Tracker
    run = track if run is None else run
    calls = {"n": 0}
    original = Tracker.track

    def crash(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == at_call:
            raise KeyboardInterrupt
        return original(self, *a, **k)

    monkeypatch.setattr(Tracker, "track", crash)
    with pytest.raises(KeyboardInterrupt):
        run(scene, out, opts, progress=False)
    monkeypatch.setattr(Tracker, "track", original)
