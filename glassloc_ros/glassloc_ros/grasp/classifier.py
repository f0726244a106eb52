"""LeNet grasp classifier (GlassLoc IV-C): 9 x S x S features -> {not graspable, graspable} (torch).

Architecture (LeNet-5 as in Caffe/GPD, sized for 100 x 100 inputs to about 0.94 M parameters):
conv 5x5 9->20, ReLU, max-pool 2; conv 5x5 20->50, ReLU, max-pool 4; fully connected -> 150, ReLU, dropout 0.5;
fully connected -> 2. The paper kept TensorFlow's LeNet defaults; that network on 100 x 100 inputs would have
~41 M parameters, so we follow the project's 0.9 M sizing. Inference is eager torch in channels-last layout with
in-place ReLUs. A frozen, ``optimize_for_inference`` TorchScript graph was measured and not adopted: 22 % less
CPU time than this at 1 thread, 20 % more at 2, and logits that differ by up to 0.012 (docs/grasp.md "Speed").
A checkpoint is ``<stem>.pt`` (state_dict) + ``<stem>.json`` (feature parameters, architecture, training info).
"""

from __future__ import annotations

import json
import os
import pickle
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from glassloc_ros.dlv.builder import DLVConfig
from glassloc_ros.dlv.cost import NORMALISATIONS
from glassloc_ros.dlv.errors import DLVInputError
from glassloc_ros.fileio import atomic_write
from glassloc_ros.grasp.errors import CheckpointError, GraspInputError
from glassloc_ros.grasp.features import NUM_CHANNELS, FeatureConfig

#: The DLV build options besides the normalisation that change what a volume's values look like, with the values
#: a checkpoint that does not record them was trained on (``DLVConfig``'s defaults: every data set before them).
DLV_OPTION_DEFAULTS: dict[str, str | int] = {
    name: getattr(DLVConfig(), name) for name in ("ray_range", "cost_window_px", "fusion")
}


def check_dlv_options(options: Mapping[str, object]) -> dict[str, str | int]:
    """``options`` completed with :data:`DLV_OPTION_DEFAULTS`; GraspInputError on an unknown name or value."""
    if not isinstance(options, Mapping):
        raise GraspInputError(f"DLV options must be a mapping of name to value, got {options!r}")
    if unknown := sorted(set(options) - set(DLV_OPTION_DEFAULTS)):
        raise GraspInputError(f"unknown DLV options {unknown}; known: {sorted(DLV_OPTION_DEFAULTS)}")
    full = {**DLV_OPTION_DEFAULTS, **options}
    if not isinstance(full["cost_window_px"], int):  # a .json may hold 3.0 or "3"; DLVConfig compares ints
        raise GraspInputError(f"dlv cost_window_px must be an odd integer >= 1, got {full['cost_window_px']!r}")
    try:
        DLVConfig(**full).validate()  # the builder's own checks of these options
    except DLVInputError as err:
        raise GraspInputError(f"dlv {err}") from err
    return full


CHECKPOINT_FORMAT = 1


class LeNet(nn.Module):
    """LeNet for (B, 9, S, S) features; returns (B, 2) logits (class 1 = graspable)."""

    def __init__(self, image_size: int = 100, *, hidden: int = 150) -> None:
        super().__init__()
        if image_size < 24:
            raise GraspInputError(f"LeNet needs image_size >= 24, got {image_size}")
        self.image_size = int(image_size)
        self.hidden = int(hidden)
        self.features = nn.Sequential(
            nn.Conv2d(NUM_CHANNELS, 20, 5),
            nn.ReLU(inplace=True),  # in place: one pass less over the largest activations (no parameters)
            nn.MaxPool2d(2),
            nn.Conv2d(20, 50, 5),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(4),
        )
        side = ((image_size - 4) // 2 - 4) // 4
        self.classifier = nn.Sequential(
            nn.Flatten(),
            nn.Linear(50 * side * side, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(0.5),
            nn.Linear(hidden, 2),
        )
        # Per-channel input standardisation, set from the training set (DLV likelihoods are small, ~0.01-0.1,
        # and a LeNet on raw values of that scale barely moves from its initial constant output).
        self.register_buffer("input_mean", torch.zeros(NUM_CHANNELS))
        self.register_buffer("input_std", torch.ones(NUM_CHANNELS))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = (x - self.input_mean[None, :, None, None]) / self.input_std[None, :, None, None]
        return self.classifier(self.features(x))


def num_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@dataclass
class TrainConfig:
    """Training loop settings (Adam on cross-entropy, class-balanced weights)."""

    epochs: int = 10
    batch_size: int = 64
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 1234
    max_steps: int | None = None
    standardise: bool = True
    warm_start: bool = False  # continue from the current weights and input standardisation (mining rounds)


class GraspClassifier:
    """A LeNet with its feature parameters: score features, train, save and load.

    ``dlv_normalisation`` is the ``DLVConfig.normalisation`` of the volumes it was trained on (saved in the
    ``.json``; checkpoints without it were trained on "eq3"): features of volumes built otherwise have another
    scale and contrast, so the detector refuses them. ``dlv_options`` are the training volumes' other
    :data:`DLV_OPTION_DEFAULTS` options (saved too; missing ones = the defaults): they change the values less,
    so a volume built otherwise gets a warning (:meth:`dlv_option_mismatches`).
    """

    def __init__(
        self,
        feature_config: FeatureConfig | None = None,
        *,
        device: str | torch.device = "cpu",
        dlv_normalisation: str = "eq3",
        dlv_options: Mapping[str, object] | None = None,
    ) -> None:
        if dlv_normalisation not in NORMALISATIONS:
            raise GraspInputError(f"dlv_normalisation must be one of {NORMALISATIONS}, got {dlv_normalisation!r}")
        self.feature_config = feature_config or FeatureConfig()
        self.device = torch.device(device)
        self.dlv_normalisation = dlv_normalisation
        self.dlv_options = check_dlv_options(dlv_options or {})
        self.model = LeNet(self.feature_config.image_size).to(self.device)
        self.info: dict = {}

    # ------------------------------------------------------------------------------------------ inference
    @torch.inference_mode()
    def scores(self, features: torch.Tensor | np.ndarray, *, batch: int = 256) -> np.ndarray:
        """(N, 9, S, S) features -> (N,) probability of 'graspable' (softmax of the logits).

        Inference runs in ``torch.inference_mode`` with the network and the batches in channels-last layout
        (about 1.5x faster on CPU here; the values are unchanged up to float rounding).
        """
        x = torch.as_tensor(features, dtype=torch.float32)
        S = self.feature_config.image_size
        if x.ndim != 4 or x.shape[1:] != (NUM_CHANNELS, S, S):
            raise GraspInputError(f"features must be (N, {NUM_CHANNELS}, {S}, {S}), got {tuple(x.shape)}")
        self.model.eval()
        self.model.to(memory_format=torch.channels_last)
        out = [
            torch.softmax(
                self.model(x[i : i + batch].to(self.device).contiguous(memory_format=torch.channels_last)), dim=1
            )[:, 1].cpu()
            for i in range(0, len(x), batch)
        ]
        return torch.cat(out).numpy().astype(np.float64) if out else np.zeros(0)

    # ------------------------------------------------------------------------------------------- training
    def train(
        self,
        features: np.ndarray | torch.Tensor,
        labels: np.ndarray,
        config: TrainConfig | None = None,
        *,
        progress: Callable[[str], None] | None = None,
        validation: tuple[np.ndarray | torch.Tensor, np.ndarray] | None = None,
    ) -> list[float]:
        """Train on (N, 9, S, S) features and (N,) {0, 1} labels; returns the mean loss of every epoch.

        Deterministic for a given seed on CPU (torch.manual_seed + a seeded shuffling generator). With
        ``validation`` = (features, labels) the class-weighted loss on that set after every epoch is kept in
        ``self.info["validation_loss"]`` (for loss curves; it does not steer training).
        """
        config = config or TrainConfig()
        x = torch.as_tensor(features, dtype=torch.float32)
        if x.is_inference():  # features from FeatureExtractor.extract: autograd cannot save inference tensors
            x = x.clone()
        y = torch.as_tensor(np.asarray(labels), dtype=torch.int64)
        if len(x) != len(y) or len(x) == 0:
            raise GraspInputError(f"need matching non-empty features and labels, got {len(x)} and {len(y)}")
        if not torch.all((y == 0) | (y == 1)):
            raise GraspInputError("labels must be 0 (not graspable) or 1 (graspable)")
        torch.manual_seed(config.seed)
        gen = torch.Generator().manual_seed(config.seed)
        if not config.warm_start:
            self.model = LeNet(self.feature_config.image_size, hidden=self.model.hidden).to(self.device)
        if config.standardise and not config.warm_start:
            self.model.input_mean.copy_(x.mean(dim=(0, 2, 3)))
            self.model.input_std.copy_(x.std(dim=(0, 2, 3)).clamp(min=1e-6))
        counts = torch.bincount(y, minlength=2).clamp(min=1).float()
        loss_fn = nn.CrossEntropyLoss(weight=(counts.sum() / (2 * counts)).to(self.device))
        opt = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        history: list[float] = []
        val_history: list[float] = []
        step = 0
        for epoch in range(config.epochs):
            self.model.train()
            order = torch.randperm(len(x), generator=gen)
            total, seen = 0.0, 0
            for i in range(0, len(x), config.batch_size):
                idx = order[i : i + config.batch_size]
                xb, yb = x[idx].to(self.device), y[idx].to(self.device)
                opt.zero_grad()
                loss = loss_fn(self.model(xb), yb)
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
                seen += len(idx)
                step += 1
                if config.max_steps is not None and step >= config.max_steps:
                    break
            history.append(total / max(seen, 1))
            msg = f"epoch {epoch + 1}/{config.epochs}: loss {history[-1]:.4f} ({seen} samples)"
            if validation is not None:
                val_history.append(self._loss(validation[0], validation[1], loss_fn, config.batch_size))
                msg += f", held-out loss {val_history[-1]:.4f}"
            if progress is not None:
                progress(msg)
            if config.max_steps is not None and step >= config.max_steps:
                break
        self.model.eval()
        self.info = {"train_samples": len(x), "positives": int(y.sum()), "epochs": len(history), "loss": history}
        if validation is not None:
            self.info["validation_loss"] = val_history
        return history

    @torch.inference_mode()
    def _loss(self, features, labels, loss_fn: nn.Module, batch: int) -> float:
        """Mean ``loss_fn`` of the network in eval mode over a labelled set."""
        x = torch.as_tensor(features, dtype=torch.float32)
        y = torch.as_tensor(np.asarray(labels), dtype=torch.int64)
        self.model.eval()
        total = sum(
            loss_fn(self.model(x[i : i + batch].to(self.device)), y[i : i + batch].to(self.device)).item()
            * len(y[i : i + batch])
            for i in range(0, len(x), batch)
        )
        return total / max(len(x), 1)

    def dlv_option_mismatches(self, stated: Mapping[str, object]) -> list[str]:
        """How a volume's stated build options differ from the training volumes', one phrase each.

        Options stated as "" or 0 (a producer that does not say) and names this classifier does not record are
        skipped, so only a known difference is reported.
        """
        return [
            f"{name} {value!r} (the model's: {self.dlv_options[name]!r})"
            for name, value in stated.items()
            if name in self.dlv_options and value not in ("", 0, None) and value != self.dlv_options[name]
        ]

    # ------------------------------------------------------------------------------------------ checkpoints
    def save(self, path: str | os.PathLike) -> Path:
        """Write ``<stem>.pt`` and ``<stem>.json`` atomically; returns the .pt path."""
        pt = Path(path).with_suffix(".pt")
        pt.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": CHECKPOINT_FORMAT,
            "architecture": "LeNet",
            "hidden": self.model.hidden,
            "features": self.feature_config.to_dict(),
            "dlv_normalisation": self.dlv_normalisation,
            "dlv_options": self.dlv_options,
            "info": self.info,
        }
        for target, write in (
            (pt, lambda f: torch.save(self.model.state_dict(), f)),
            (pt.with_suffix(".json"), lambda f: f.write(json.dumps(meta, indent=2).encode())),
        ):
            atomic_write(target, write)
        return pt

    @classmethod
    def load(cls, path: str | os.PathLike, *, device: str | torch.device = "cpu") -> GraspClassifier:
        """Read a checkpoint written by :meth:`save`; CheckpointError if missing, corrupt or inconsistent."""
        pt = Path(path).with_suffix(".pt")
        meta_path = pt.with_suffix(".json")
        try:
            meta = json.loads(meta_path.read_text())
            state = torch.load(pt, map_location=torch.device(device), weights_only=True)
        except (OSError, ValueError, RuntimeError, EOFError, pickle.UnpicklingError) as err:
            raise CheckpointError(f"cannot read classifier checkpoint {pt} (+ .json): {err}") from err
        if meta.get("format") != CHECKPOINT_FORMAT or meta.get("architecture") != "LeNet":
            raise CheckpointError(f"{meta_path}: unsupported checkpoint format {meta.get('format')}")
        try:
            clf = cls(
                FeatureConfig.from_dict(meta.get("features", {})),
                device=device,
                dlv_normalisation=meta.get("dlv_normalisation", "eq3"),
                dlv_options=meta.get("dlv_options", {}),
            )
        except GraspInputError as err:
            raise CheckpointError(f"{meta_path}: {err}") from err
        clf.model = LeNet(clf.feature_config.image_size, hidden=int(meta.get("hidden", 150))).to(clf.device)
        try:
            # checkpoints written before input standardisation existed have no input_mean/std: identity
            missing = clf.model.load_state_dict(state, strict=False)
            extra = set(missing.missing_keys) - {"input_mean", "input_std"}
            if extra or missing.unexpected_keys:
                raise RuntimeError(f"missing {sorted(extra)}, unexpected {sorted(missing.unexpected_keys)}")
        except RuntimeError as err:
            raise CheckpointError(f"{pt}: weights do not match the LeNet of {meta_path}: {err}") from err
        clf.model.eval()
        clf.info = meta.get("info", {})
        return clf
