"""Lightning modules and the data module that train the snippet models of
:mod:`torchmocap.motion.neural` from tracked pose sequences."""
from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, TensorDataset

from torchmocap.motion.neural import SnippetMLP


class SnippetDataModule(L.LightningDataModule):
    """Training (and optional validation) arrays: ``X (N, d)`` snippets, ``y`` targets
    (``(N, 84)`` float joints or ``(N,)`` int class ids)."""

    def __init__(self, X, y, X_val=None, y_val=None, batch_size: int = 64, seed: int = 0):
        super().__init__()
        self.X, self.y, self.X_val, self.y_val = X, y, X_val, y_val
        self.batch_size = batch_size
        self.seed = seed

    @staticmethod
    def _ds(X, y):
        y = torch.as_tensor(np.asarray(y))
        return TensorDataset(torch.as_tensor(np.asarray(X, np.float32)), y)

    def train_dataloader(self):
        g = torch.Generator().manual_seed(self.seed)
        return DataLoader(self._ds(self.X, self.y), batch_size=self.batch_size, shuffle=True, generator=g)

    def val_dataloader(self):
        if self.X_val is None:
            return []
        return DataLoader(self._ds(self.X_val, self.y_val), batch_size=256)


class _SnippetModule(L.LightningModule):
    def __init__(self, model: SnippetMLP, learning_rate: float, weight_decay: float):
        super().__init__()
        self.model = model
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay

    def configure_optimizers(self):
        return torch.optim.AdamW(self.model.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay)

    def training_step(self, batch, _):
        loss, _ = self._loss(*batch)
        self.log("train_loss", loss, prog_bar=True)
        return loss

    def validation_step(self, batch, _):
        loss, metric = self._loss(*batch)
        self.log("val_loss", loss, prog_bar=True)
        self.log("val_metric", metric, prog_bar=True)


class NextPoseModule(_SnippetModule):
    """Loss: mean Euclidean joint distance (m) of the predicted next pose; metric in mm."""

    def _loss(self, x, y):
        d = (self.model(x) - y).reshape(len(x), -1, 3).norm(dim=-1).mean()
        return d, 1000 * d


class ActivityModule(_SnippetModule):
    """Loss: cross entropy; metric: frame accuracy."""

    def _loss(self, x, y):
        logits = self.model(x)
        return torch.nn.functional.cross_entropy(logits, y), (logits.argmax(1) == y).float().mean()


def fit_mlp(kind: str, X: np.ndarray, y: np.ndarray, n_out: int, cfg: dict, progress: bool = False) -> SnippetMLP:
    """Train a :class:`SnippetMLP` with Lightning on CPU; returns it in eval mode."""
    L.seed_everything(cfg.get("seed", 0), verbose=False)
    model = SnippetMLP(X.shape[1], n_out, tuple(cfg["hidden"]), cfg["dropout"])
    model.mean.copy_(torch.as_tensor(X.mean(0)))
    model.std.copy_(torch.as_tensor(X.std(0) + 1e-3))
    module = (NextPoseModule if kind == "next_pose" else ActivityModule)(model, cfg["learning_rate"], cfg["weight_decay"])
    trainer = L.Trainer(max_epochs=cfg["epochs"], accelerator="cpu", devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=progress, enable_model_summary=False,
                        deterministic=True)
    trainer.fit(module, SnippetDataModule(X, y, batch_size=cfg["batch_size"], seed=cfg.get("seed", 0)))
    return model.eval()
