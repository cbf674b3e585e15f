"""Weight functions of the observation model (eqs 4.27-4.30), checked by hand."""
from __future__ import annotations

import math

import pytest
import torch

from torchmocap.errors import InputError
from torchmocap.observe.weights import (WeightFunction, combine_weights, normalised_log_weights,
                                        relative_weights, sharpen_ab, sharpen_power,
                                        survival_diagnostic)


def test_relative_weights_by_hand():
    w = relative_weights(torch.tensor([10, 20, 30, 50]))
    assert torch.allclose(w, torch.tensor([1.0, 0.75, 0.5, 0.0], dtype=torch.float64))
    assert torch.equal(relative_weights(torch.tensor([7, 7, 7])), torch.ones(3, dtype=torch.float64))


def test_sharpening_by_hand():
    w = torch.tensor([1.0, 0.75, 0.5, 0.0], dtype=torch.float64)
    assert torch.allclose(sharpen_power(w, 2.0), torch.tensor([1.0, 0.5625, 0.25, 0.0], dtype=torch.float64))
    # 1 - (1 - 0.5^2)^3 = 1 - 0.421875
    assert sharpen_ab(torch.tensor([0.5], dtype=torch.float64), a=2, b=3).item() == pytest.approx(0.578125)
    assert sharpen_ab(w).tolist()[0] == 1.0 and sharpen_ab(w).tolist()[-1] == 0.0
    with pytest.raises(InputError):
        sharpen_power(w, 0.0)


def test_log_weights_and_survival_diagnostic():
    lw = normalised_log_weights(torch.tensor([1.0, 1.0, 2.0, 0.0]))
    assert torch.allclose(lw.exp(), torch.tensor([0.25, 0.25, 0.5, 0.0], dtype=torch.float64))
    assert lw[3] == -math.inf
    # D = 1 / (0.25^2 + 0.25^2 + 0.5^2) = 1 / 0.375
    assert survival_diagnostic(lw) == pytest.approx(1 / 0.375)
    assert survival_diagnostic(normalised_log_weights(torch.ones(10))) == pytest.approx(10.0)
    with pytest.raises(InputError):
        normalised_log_weights(torch.zeros(3))


def test_weight_function_controls_survivors():
    errors = torch.linspace(1000, 5000, 1000)
    D = {s: survival_diagnostic(WeightFunction(sharpening=s)(errors)) for s in ("none", "power", "ab")}
    # uniformly spread weights: D = (sum w)^2 / sum w^2 = 0.75 N for w uniform on [0, 1]
    assert D["none"] == pytest.approx(750, rel=0.01)
    # w^8: D = (1/9)^2 / (1/17) N = 0.21 N; fewer survivors than without sharpening
    assert D["power"] == pytest.approx(1000 * 17 / 81, rel=0.02)
    assert D["ab"] < D["none"]
    assert torch.allclose(combine_weights(torch.ones(2), torch.zeros(2)), torch.full((2,), 0.7))
    with pytest.raises(InputError, match="sharpening"):
        WeightFunction(sharpening="cubic")
    with pytest.raises(InputError, match="non-finite"):
        relative_weights(torch.tensor([1.0, float("nan")]))
