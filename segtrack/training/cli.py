"""``SegTrackCLI``: the LightningCLI behind ``python train.py fit --config configs/<name>.yaml``.

On top of LightningCLI it adds:

- ``--run_name`` (default: the stem of the first ``--config`` file) and ``--checkpoint_root``
  (default ``checkpoints``): checkpoints go to ``<checkpoint_root>/<run_name>/``: ``last.ckpt``,
  the best by ``checkpoint.monitor`` (``best-*.ckpt``) and the resolved ``config.yaml``.
- ``checkpoint.*``: the ``ModelCheckpoint`` options (monitor, mode, ...), and
  ``--last_every_n_steps N`` to also refresh ``last.ckpt`` every N steps (mid-epoch resume).
- ``--log_root`` (default ``runs``): TensorBoard logs in ``<log_root>/<run_name>/`` when the config
  names no logger.
- Always-on callbacks: learning-rate monitor (``lr``), TensorBoard mask panels; checkpoints are
  written atomically (:class:`~segtrack.training.checkpoint.AtomicCheckpointIO`), so
  ``--ckpt_path last`` after any crash resumes from a complete file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI, SaveConfigCallback
from lightning.pytorch.plugins.io import CheckpointIO

from segtrack.training.callbacks import MaskPanelLogger
from segtrack.training.checkpoint import AtomicCheckpointIO
from segtrack.training.datamodule import MotsDataModule
from segtrack.training.module import SegTrackModule
from segtrack.utils.atomic import atomic_write_text

DEFAULT_MONITOR = "val/sMOTSA_mean"


class CheckpointDirConfigSaver(SaveConfigCallback):
    """Write the resolved config as ``config.yaml`` beside the run's checkpoints (rank 0, atomic)."""

    def __init__(self, parser: LightningArgumentParser, config: Any, **kwargs: Any) -> None:
        kwargs["save_to_log_dir"] = False
        super().__init__(parser, config, **kwargs)

    def save_config(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        ckpt = trainer.checkpoint_callback
        dirpath = getattr(ckpt, "dirpath", None)
        if not dirpath:
            return
        text = self.parser.dump(self.config, skip_none=False)
        atomic_write_text(Path(dirpath) / self.config_filename, text)


class SegTrackCLI(LightningCLI):
    """LightningCLI with segtrack's run layout; see the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("model_class", SegTrackModule)
        kwargs.setdefault("datamodule_class", MotsDataModule)
        kwargs.setdefault("subclass_mode_model", True)
        kwargs.setdefault("subclass_mode_data", True)
        kwargs.setdefault("save_config_callback", CheckpointDirConfigSaver)
        # Resuming re-saves the same config; refusing to overwrite would block --ckpt_path last.
        kwargs.setdefault("save_config_kwargs", {"overwrite": True})
        kwargs.setdefault("seed_everything_default", 0)
        super().__init__(*args, **kwargs)

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument("--run_name", type=Optional[str], default=None,
                            help="run folder name (default: the stem of the first --config file)")
        parser.add_argument("--checkpoint_root", type=str, default="checkpoints",
                            help="checkpoints go to <checkpoint_root>/<run_name>/")
        parser.add_argument("--log_root", type=str, default="runs",
                            help="TensorBoard logs go to <log_root>/<run_name>/ when no logger is configured")
        parser.add_argument("--last_every_n_steps", type=int, default=0,
                            help="also refresh last.ckpt every N optimiser steps (mid-epoch resume); 0 = off")
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults({
            "checkpoint.monitor": DEFAULT_MONITOR,
            "checkpoint.mode": "max",
            "checkpoint.save_last": True,
            "checkpoint.save_top_k": 1,
            "checkpoint.filename": "best-epoch{epoch:03d}-step{step:06d}",
            "checkpoint.auto_insert_metric_name": False,
            # Both checkpoint callbacks refresh the same last.ckpt; with Lightning's version
            # counter the second writer would create last-v1.ckpt beside it instead.
            "checkpoint.enable_version_counter": False,
        })

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        run = config.get("run_name") or _config_stem(config) or "default"
        config["run_name"] = run
        if not config.get("checkpoint.dirpath"):
            config["checkpoint.dirpath"] = str(Path(config["checkpoint_root"]) / run)
        logger = config.get("trainer.logger")
        if logger is None or logger is True:
            config["trainer.logger"] = {
                "class_path": "lightning.pytorch.loggers.TensorBoardLogger",
                "init_args": {"save_dir": str(Path(config["log_root"])), "name": run, "version": ""},
            }

    def instantiate_trainer(self, **kwargs: Any) -> Trainer:
        extra = [self._get(self.config_init, key) for key in self._parser(self.subcommand).callback_keys]
        every = int(self._get(self.config_init, "last_every_n_steps", default=0) or 0)
        if every < 0:
            raise ValueError(f"--last_every_n_steps: expected >= 0, got {every}")
        if every:
            main = self._get(self.config_init, "checkpoint")
            # A second, step-triggered checkpoint that only refreshes last.ckpt: Lightning forbids
            # mixing step and epoch triggers in one ModelCheckpoint, and the best-by-metric one
            # must stay on validation epochs.
            extra.append(ModelCheckpoint(dirpath=main.dirpath, save_last=True, save_top_k=0,
                                         every_n_train_steps=every, monitor=None,
                                         enable_version_counter=False))
        trainer_config = {**self._get(self.config_init, "trainer", default={}), **kwargs}
        if trainer_config.get("logger") is not False:
            extra.append(LearningRateMonitor(logging_interval="step"))
        extra.append(MaskPanelLogger())
        plugins = trainer_config.get("plugins") or []
        plugins = list(plugins) if isinstance(plugins, (list, tuple)) else [plugins]
        if not any(isinstance(p, CheckpointIO) for p in plugins):
            plugins.append(AtomicCheckpointIO())
        trainer_config["plugins"] = plugins
        return self._instantiate_trainer(trainer_config, extra)


def _config_stem(config: Any) -> Optional[str]:
    paths = config.get("config") or []
    for path in paths:
        text = str(getattr(path, "relative", None) or getattr(path, "absolute", None) or path)
        if text:
            return Path(text).stem
    return None
