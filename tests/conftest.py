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
