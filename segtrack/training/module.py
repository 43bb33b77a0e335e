"""``SegTrackModule``: the thin LightningModule around :class:`segtrack.models.SegTrackNet`.

It owns the steps, the loss-weight table and logging; the optimiser and learning-rate schedule
come from :mod:`segtrack.training.schedules`, the tracker validation runs from
:meth:`segtrack.tracking.TrackerConfig.with_overrides`. The network it wraps (``self.net``)
imports no Lightning, so export and inference never need this file.

Logged scalars: ``train/<loss>`` (raw), ``train/weighted/<loss>``, ``train/loss`` (weighted sum),
``lr`` (by ``LearningRateMonitor``), and after each validation epoch ``val/sMOTSA_car``,
``val/sMOTSA_pedestrian``, ``val/sMOTSA_mean``, ``val/MOTSA_*``, ``val/MOTSP_*``, ``val/IDS_*``,
``val/HOTA_*`` from streaming, tracking and evaluating the whole val sequences exactly as
``segtrack track`` + ``segtrack eval`` do (see :mod:`segtrack.training.validation`).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from lightning.pytorch import LightningDataModule, LightningModule
from lightning.pytorch.utilities import rank_zero_info, rank_zero_warn
from lightning.pytorch.utilities.types import OptimizerLRSchedulerConfig

from segtrack.models import ModelConfig, build_model
from segtrack.models.pretrained import PretrainedWeightsError, load_pretrained
from segtrack.pipeline import STREAMING_KEY, DetectionCollector, flatten_metrics, track_and_evaluate
from segtrack.tracking import TrackedObject, TrackerConfig
from segtrack.training.callbacks import check_finite_losses
from segtrack.training.checkpoint import MODEL_CONFIG_KEY, TRACKER_CONFIG_KEY
from segtrack.training.cli_values import to_plain
from segtrack.training.schedules import build_optimizer, build_scheduler, check_optimization, use_fused_adam
from segtrack.training.validation import ValSequence, collect_sequence, gather_collectors, stream_settings

#: The network's training losses and their default weights (Track R-CNN weighs all terms 1).
DEFAULT_LOSS_WEIGHTS: dict[str, float] = {
    "loss_objectness": 1.0,
    "loss_rpn_box_reg": 1.0,
    "loss_classifier": 1.0,
    "loss_box_reg": 1.0,
    "loss_mask": 1.0,
    "loss_association": 1.0,
}

#: One training window as ``MotsWindowDataset`` yields it: frames, per-frame targets, info.
Window = tuple[torch.Tensor, list[dict[str, torch.Tensor]], dict[str, Any]]


class SegTrackModule(LightningModule):
    """Train and validate a :class:`segtrack.models.SegTrackNet`.

    Args:
        network: fields of :class:`segtrack.models.ModelConfig` (nested mapping; unspecified fields
            keep their defaults). Stored, fully resolved, as ``hyper_parameters["model_config"]``.
        loss_weights: weight per network loss name (missing names weigh 1; unknown names are an error).
        optimizer: ``adam`` (Track R-CNN), ``adamw`` or ``sgd`` (momentum ``momentum``).
        lr: base learning rate.
        weight_decay: L2 / decoupled weight decay.
        momentum: SGD momentum (ignored by Adam).
        lr_schedule: ``constant``, ``step`` (multiply by ``lr_gamma`` at each step in
            ``lr_milestones``) or ``cosine`` (to ``lr * min_lr_ratio`` at the last training step,
            ``trainer.max_steps`` or the epochs' steps). Every schedule is a function of the
            optimiser step alone, so a run is the same on every machine and a resumed run equals
            the uninterrupted one; ``trainer.max_time`` only stops a run early (a cosine cut short
            by the clock has not annealed).
        warmup_steps: linear warm-up from ``lr / 10`` over this many optimiser steps.
        tracker_config: YAML of ``segtrack.tracking.TrackerConfig`` used by validation (default:
            the tracker's Track R-CNN values); the resolved config travels in the checkpoint.
        tracker_overrides: fields that override the tracker YAML (e.g. per-class thresholds).
        pretrained_backbone: where training starts from: a local file with a torchvision ImageNet
            ResNet or COCO Mask R-CNN state dict, or ``torchvision:<Enum>.<member>`` read from
            torchvision's local cache (see :mod:`segtrack.models.pretrained`). Read once, at
            construction; checkpoints never read it again.
        mask_threshold: probability above which a predicted mask pixel is foreground.
        num_val_panels: validation frames drawn into TensorBoard image panels.
        iou_rule: evaluation matching rule (``trackeval``: IoU >= 0.5, ``mots_tools``: > 0.5).
        val_loss: also compute the training losses on val windows (``val/loss``; costs a second pass).
        channels_last: train with the network's weights and frames in channels-last (NHWC) memory
            layout, which oneDNN's CPU convolutions run faster (the demo's training step 1.12x,
            ``bench/train_step.py``). A speed option only: the same arithmetic, checkpoints as usual.
    """

    def __init__(
        self,
        network: Optional[dict[str, Any]] = None,
        loss_weights: Optional[dict[str, float]] = None,
        optimizer: str = "adam",
        lr: float = 1e-4,
        weight_decay: float = 0.0,
        momentum: float = 0.9,
        lr_schedule: str = "constant",
        lr_milestones: Optional[list[int]] = None,
        lr_gamma: float = 0.1,
        min_lr_ratio: float = 0.01,
        warmup_steps: int = 0,
        tracker_config: Optional[str] = None,
        tracker_overrides: Optional[dict[str, Any]] = None,
        pretrained_backbone: Optional[str] = None,
        mask_threshold: float = 0.5,
        num_val_panels: int = 4,
        iou_rule: str = "trackeval",
        val_loss: bool = False,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        check_optimization(optimizer, lr_schedule, lr)
        weights = dict(DEFAULT_LOSS_WEIGHTS)
        for name, value in to_plain(loss_weights or {}).items():
            if name not in DEFAULT_LOSS_WEIGHTS:
                raise ValueError(f"model.init_args.loss_weights: unknown loss {name!r}; "
                                 f"expected some of {sorted(DEFAULT_LOSS_WEIGHTS)}")
            if not (isinstance(value, (int, float)) and math.isfinite(float(value)) and float(value) >= 0):
                raise ValueError(f"model.init_args.loss_weights.{name}: expected a finite weight >= 0, got {value!r}")
            weights[name] = float(value)
        if "backbone_weights" in (network or {}):
            raise ValueError("model.init_args.network.backbone_weights: no longer a network field; pass the file "
                             "as model.init_args.pretrained_backbone")
        try:
            cfg = ModelConfig.from_dict(to_plain(network or {}))
        except (TypeError, ValueError) as err:
            # Name the config key the user wrote, not the dataclass behind it.
            raise ValueError(re.sub(r"^ModelConfig\b", "model.init_args.network", str(err))) from err
        tracker = _resolve_tracker(tracker_config, to_plain(tracker_overrides or {}))

        self.model_config = cfg
        self.loss_weights = weights
        self.tracker_cfg = tracker
        self.net = build_model(cfg)
        if pretrained_backbone:
            # Read once, here: from now on the weights live in the state dict, and checkpoints
            # rebuild the network without this file (the name stays in hparams as provenance).
            failure: Optional[Exception] = None
            try:
                loaded = load_pretrained(self.net, pretrained_backbone)
            except (FileNotFoundError, PretrainedWeightsError) as err:
                failure = type(err)(f"model.init_args.pretrained_backbone: {err}")
            if failure is not None:  # raised outside the except: the CLI prints a chain's innermost error
                raise failure
            rank_zero_info(loaded.summary())
        elif cfg.norm == "frozen_bn":
            rank_zero_warn("model.init_args.pretrained_backbone is null with norm frozen_bn: the ResNet starts "
                           "random and its frozen norm layers do not normalise; pass a pretrained file")

        self.save_hyperparameters()
        # The rebuild-from-file contract: plain dicts only, fully resolved (so a later change of
        # ModelConfig defaults cannot change what an old checkpoint rebuilds).
        self.hparams["network"] = cfg.to_dict()
        self.hparams[MODEL_CONFIG_KEY] = cfg.to_dict()
        self.hparams["loss_weights"] = weights
        self.hparams[TRACKER_CONFIG_KEY] = tracker.to_dict()

        self.val_collector = DetectionCollector(keep_images=num_val_panels)
        self.val_panels: list[tuple[str, np.ndarray, list[TrackedObject]]] = []
        self.last_val_metrics: dict[str, Any] = {}

    # ------------------------------------------------------------------ steps
    def forward(
        self, images: torch.Tensor, targets: Optional[list[dict[str, torch.Tensor]]] = None
    ) -> tuple[dict[str, torch.Tensor], list[dict[str, torch.Tensor]]]:
        return self.net(images, targets)

    def setup(self, stage: str) -> None:
        # before the strategy moves the model, wraps it (DDP) and builds the optimiser
        if stage == "fit" and self.hparams.get("channels_last", False):
            self.net.to(memory_format=torch.channels_last)

    def on_train_start(self) -> None:
        # A resumed run restores the optimiser's moments in the memory layout they were saved in
        # (channels-last or not); the fused Adam kernel walks parameter, gradient and moments in
        # memory order and silently mixes elements when their layouts differ. Give every moment
        # its parameter's layout.
        for optimizer in self.trainer.optimizers:
            for param, state in optimizer.state.items():
                for key, value in state.items():
                    if isinstance(value, torch.Tensor) and value.shape == param.shape and value.stride() != param.stride():
                        state[key] = torch.empty_like(param, dtype=value.dtype).copy_(value)

    def _window_losses(self, batch: list[Window]) -> dict[str, torch.Tensor]:
        """Raw losses averaged over the windows of the batch (one network call per window)."""
        totals: dict[str, torch.Tensor] = {}
        for images, targets, _info in batch:
            if self.hparams.get("channels_last", False):
                images = images.contiguous(memory_format=torch.channels_last)
            losses, _ = self.net(images, targets)
            for name, value in losses.items():
                totals[name] = totals[name] + value if name in totals else value
        return {name: value / len(batch) for name, value in totals.items()}

    def training_step(self, batch: list[Window], batch_idx: int) -> torch.Tensor:
        raw = self._window_losses(batch)
        weighted = {name: value * self.loss_weights.get(name, 1.0) for name, value in raw.items()}
        total = torch.stack(list(weighted.values())).sum()
        # Before backward: a NaN must never reach the optimiser or a checkpoint.
        check_finite_losses({**raw, "loss": total}, self.global_step)
        n = len(batch)
        for name, value in raw.items():
            self.log(f"train/{name}", value.detach(), batch_size=n)
            self.log(f"train/weighted/{name}", weighted[name].detach(), batch_size=n)
        self.log("train/loss", total.detach(), prog_bar=True, batch_size=n)
        return total

    def on_validation_epoch_start(self) -> None:
        self.val_collector = DetectionCollector(keep_images=self.hparams.num_val_panels)
        self.val_panels = []

    def validation_step(self, batch: ValSequence, batch_idx: int) -> None:
        """Stream one whole val sequence through the network as ``segtrack track`` does (same
        window, keep/offset, carried state, source-size masks) and collect its detections."""
        if self.hparams.val_loss:
            self._log_val_loss(batch)
        settings = stream_settings(self.model_config, self._datamodule(), float(self.hparams.mask_threshold))
        collect_sequence(self.net, self.model_config, batch, settings, self.tracker_cfg, self.val_collector, self.device)

    def _log_val_loss(self, sequence: ValSequence) -> None:
        windows = list(sequence.windows())
        if not windows:
            return
        was_training = self.net.training
        self.net.train()
        with torch.no_grad():
            raw = self._window_losses(windows)
        self.net.train(was_training)
        if raw:
            total = sum(v * self.loss_weights.get(k, 1.0) for k, v in raw.items())
            self.log("val/loss", total, batch_size=len(windows), sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        collector = self._gather_collector()
        if len(collector) == 0:
            return
        root = self._val_root()
        if root is None:
            return
        metrics, _results, tracked = track_and_evaluate(
            collector, root, self.tracker_cfg, iou_rule=self.hparams.iou_rule
        )
        self.last_val_metrics = metrics
        flat = flatten_metrics(metrics)
        # Every rank computed the same numbers from the gathered detections: no reduction needed.
        for name, value in flat.items():
            self.log(name, value, prog_bar=name in ("val/sMOTSA_car", "val/sMOTSA_pedestrian"), sync_dist=False,
                     rank_zero_only=False)
        self.val_panels = [
            (f"{seq}_{frame:06d}", image, tracked.get((seq, frame), []))
            for (seq, frame), image in sorted(collector.images.items())
        ]

    def _gather_collector(self) -> DetectionCollector:
        """Under DDP each rank streamed a share of the sequences; all ranks get the union."""
        if self._trainer is None or self.trainer.world_size <= 1:
            return self.val_collector
        return gather_collectors(self.val_collector, self.trainer.world_size)

    def _datamodule(self) -> Optional[LightningDataModule]:
        return getattr(self._trainer, "datamodule", None) if self._trainer is not None else None

    def _val_root(self) -> Optional[str]:
        root = getattr(self._datamodule(), "root", None)
        return None if root is None else str(root)

    # ------------------------------------------------------------------ exact resume
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # The RPN / RoI samplers draw from torch's global generator: saving it makes a resumed
        # run draw the same samples as the uninterrupted one (a ByteTensor: weights_only-safe).
        checkpoint["segtrack_torch_rng"] = torch.get_rng_state()
        # How validation streamed (the training window, keep/offset rule, mask threshold):
        # `segtrack track` / `segtrack tune` run the checkpoint the same way by default.
        settings = stream_settings(self.model_config, self._datamodule(), float(self.hparams.mask_threshold))
        checkpoint.setdefault("hyper_parameters", {})[STREAMING_KEY] = settings.to_dict()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get("segtrack_torch_rng")
        if isinstance(state, torch.Tensor):
            torch.set_rng_state(state)

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self) -> OptimizerLRSchedulerConfig:
        hp = self.hparams
        params = [p for p in self.net.parameters() if p.requires_grad]
        precision = str(self.trainer.precision) if self._trainer is not None else "32"
        opt = build_optimizer(hp.optimizer, params, hp.lr, hp.weight_decay, hp.momentum,
                              use_fused_adam(params, precision))
        total_steps = max(1, int(self.trainer.estimated_stepping_batches)) if self._trainer is not None else 1
        scheduler = build_scheduler(opt, hp.lr_schedule, hp.warmup_steps, list(hp.lr_milestones or []), hp.lr_gamma,
                                    hp.min_lr_ratio, total_steps)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": scheduler, "interval": "step", "name": "lr"}}


def _resolve_tracker(path: Optional[str], overrides: dict[str, Any]) -> TrackerConfig:
    """The tracker validation runs: the YAML at ``path`` (else the defaults) with ``overrides``."""
    if path:
        if not Path(path).is_file():
            raise FileNotFoundError(f"model.init_args.tracker_config: {path} not found")
        cfg = TrackerConfig.from_yaml(path)
    else:
        cfg = TrackerConfig()
    return cfg.with_overrides(overrides, where="model.init_args.tracker_overrides") if overrides else cfg
