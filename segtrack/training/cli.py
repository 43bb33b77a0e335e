"""``SegTrackCLI``: the LightningCLI behind ``python train.py fit --config configs/<name>.yaml``.

On top of LightningCLI it adds:

- ``--run_name`` (default: the stem of the first ``--config`` file) and ``--checkpoint_root``
  (default ``checkpoints``): checkpoints go to ``<checkpoint_root>/<run_name>/``: ``last.ckpt``,
  the best by ``checkpoint.monitor`` (``best-*.ckpt``) and the resolved ``config.yaml``.
- ``checkpoint.*``: the ``ModelCheckpoint`` options (monitor, mode, ...), and
  ``--last_every_n_steps N`` to also refresh ``last.ckpt`` every N steps (mid-epoch resume).
- ``--log_root`` (default ``runs/tensorboard``): TensorBoard logs in ``<log_root>/<run_name>/``
  when the config names no logger (``tensorboard --logdir runs`` also shows the demo's logs, which
  ``segtrack demo --out runs/demo`` writes to ``runs/demo/tensorboard/``).
- Progress (unless ``trainer.enable_progress_bar: false`` or the config names a progress bar):
  Lightning's tqdm bar on a terminal, else one line every ``--progress_every_n_steps`` steps
  (default 100) with the step of the total, time left and ``train/loss``
  (:mod:`segtrack.training.console`, which also drops Lightning's litlogger tip and its
  ``_pytree`` deprecation warning).
- Always-on callbacks: learning-rate monitor (``lr``), TensorBoard mask panels; checkpoints are
  written atomically (:class:`~segtrack.training.checkpoint.AtomicCheckpointIO`), so
  ``--ckpt_path last`` after any crash resumes from a complete file. ``last.ckpt`` always holds the
  final step when training ends (not only the last multiple of ``--last_every_n_steps``).
- Input paths written in a config file resolve against that file's folder, so a config works
  from any working directory: ``model.init_args.tracker_config``, ``pretrained_backbone``,
  ``data.init_args.root`` and ``data.init_args.generate_replay.{annotations_dir,seqmap}``
  (:data:`CONFIG_INPUT_PATHS`). A path given on the command line, and the run's outputs
  (``--checkpoint_root``, ``--log_root``), stay relative to the working directory. The saved
  ``config.yaml`` holds the resolved, absolute paths.
- Bad configuration values end in one :class:`ConfigError` line naming the key and what was
  expected (unknown keys, wrong types, values the model or data module refuse), instead of
  jsonargparse's usage text and tracebacks.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import re
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import torch
import yaml
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, ProgressBar
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI, SaveConfigCallback
from lightning.pytorch.plugins.io import CheckpointIO
from lightning.pytorch.utilities.exceptions import MisconfigurationException

from segtrack.training.callbacks import MaskPanelLogger
from segtrack.training.checkpoint import AtomicCheckpointIO
from segtrack.training.console import DEFAULT_LOG_EVERY_N_STEPS, progress_bar_for, silence_lightning_noise
from segtrack.training.datamodule import MotsDataModule
from segtrack.training.module import SegTrackModule
from segtrack.utils.atomic import atomic_write_text

DEFAULT_MONITOR = "val/sMOTSA_mean"

#: Config keys that name input files or folders: relative values written in a config file resolve
#: against the file's folder (see the module docstring).
CONFIG_INPUT_PATHS: tuple[str, ...] = (
    "model.init_args.tracker_config",
    "model.init_args.pretrained_backbone",
    "data.init_args.root",
    "data.init_args.generate_replay.annotations_dir",
    "data.init_args.generate_replay.seqmap",
)
_SUBCOMMANDS = ("fit", "validate", "test", "predict")


class ConfigError(ValueError):
    """A bad value in the training config or command line; the message is one line naming the key."""


class CheckpointDirConfigSaver(SaveConfigCallback):
    """Write the resolved config as ``config.yaml`` beside the run's checkpoints (rank 0, atomic)."""

    def __init__(self, parser: LightningArgumentParser, config: Any, **kwargs: Any) -> None:
        kwargs["save_to_log_dir"] = False
        super().__init__(parser, config, **kwargs)

    def setup(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        # Written at fit start instead: in setup the file would land before ModelCheckpoint looks
        # at its folder, which then warns on every fresh run that the folder "is not empty".
        pass

    def on_fit_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        super().setup(trainer, pl_module, "fit")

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
        self._path_sources: dict[str, tuple[Path, str]] = {}
        silence_lightning_noise()
        super().__init__(*args, **kwargs)

    def init_parser(self, **kwargs: Any) -> LightningArgumentParser:
        # Raise parse errors (turned into one ConfigError line below) instead of printing the
        # 70-line usage text and exiting.
        kwargs.setdefault("exit_on_error", False)
        return super().init_parser(**kwargs)

    def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
        argv = args if isinstance(args, (list, tuple)) else (None if args is not None else _sys_argv())
        self._path_sources = _path_sources(argv or [], Path.cwd())
        try:
            super().parse_arguments(parser, args)
        except (argparse.ArgumentError, ValueError, TypeError, FileNotFoundError) as err:
            raise ConfigError(_one_line(err)) from err

    def _parse_ckpt_path(self) -> None:
        """LightningCLI re-reads a checkpoint file's hyper-parameters as the model's arguments
        (``validate --ckpt_path FILE``, ``fit --ckpt_path FILE``); ours also hold what the module
        resolved from them (``model_config``, ``tracker``, ...), which are not arguments."""
        subcommand = self.config.get("subcommand")
        ckpt_path = self.config[subcommand].get("ckpt_path") if subcommand else None
        if not ckpt_path or not Path(ckpt_path).is_file():
            return
        hparams = torch.load(ckpt_path, weights_only=True, map_location="cpu").get("hyper_parameters", {})
        accepted = set(inspect.signature(SegTrackModule.__init__).parameters) - {"self"}
        hparams = {k: v for k, v in hparams.items() if k in accepted}
        if hparams:
            self.config = self.parser.parse_object({subcommand: {"model": {"init_args": hparams}}}, self.config)

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except MisconfigurationException as err:  # the Trainer's own checks of its arguments
            raise ConfigError(f"trainer: {' '.join(str(err).split())}") from err
        except (ValueError, TypeError, FileNotFoundError) as err:
            if _raised_by_segtrack(err) is None and not isinstance(err, argparse.ArgumentError):
                raise
            raise ConfigError(_one_line(err)) from err

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument("--run_name", type=Optional[str], default=None,
                            help="run folder name (default: the stem of the first --config file)")
        parser.add_argument("--checkpoint_root", type=str, default="checkpoints",
                            help="checkpoints go to <checkpoint_root>/<run_name>/")
        parser.add_argument("--log_root", type=str, default="runs/tensorboard",
                            help="TensorBoard logs go to <log_root>/<run_name>/ when no logger is configured")
        parser.add_argument("--last_every_n_steps", type=int, default=0,
                            help="also refresh last.ckpt every N optimiser steps (mid-epoch resume); 0 = off")
        parser.add_argument("--progress_every_n_steps", type=int, default=DEFAULT_LOG_EVERY_N_STEPS,
                            help="when the output is not a terminal, one progress line every N optimiser steps "
                                 "(on a terminal: a tqdm bar)")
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
        for key, (folder, written) in self._path_sources.items():
            value = config.get(key)
            # Only the value the file wrote (a checkpoint's hyper-parameters may have replaced it).
            if isinstance(value, (str, os.PathLike)) and os.fspath(value) == written and not Path(written).is_absolute():
                config[key] = str(folder / written)
        if config.get("ckpt_path") and config.get("model.init_args.pretrained_backbone"):
            # Resuming: the checkpoint holds every weight, so the start file is not read again
            # (it may not exist on this machine).
            config["model.init_args.pretrained_backbone"] = None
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
        main = self._get(self.config_init, "checkpoint")
        # A second, step-triggered checkpoint that only refreshes last.ckpt: Lightning forbids
        # mixing step and epoch triggers in one ModelCheckpoint, and the best-by-metric one
        # must stay on validation epochs.
        extra.append(LastCheckpoint(dirpath=main.dirpath, save_last=True, save_top_k=0,
                                    every_n_train_steps=every, monitor=None,
                                    enable_version_counter=False))
        trainer_config = {**self._get(self.config_init, "trainer", default={}), **kwargs}
        if trainer_config.get("logger") is not False:
            extra.append(LearningRateMonitor(logging_interval="step"))
        extra.append(MaskPanelLogger())
        if trainer_config.get("enable_progress_bar", True) is not False:
            extra.extend(self._progress_bar(trainer_config, extra))
        plugins = trainer_config.get("plugins") or []
        plugins = list(plugins) if isinstance(plugins, (list, tuple)) else [plugins]
        if not any(isinstance(p, CheckpointIO) for p in plugins):
            plugins.append(AtomicCheckpointIO())
        trainer_config["plugins"] = plugins
        return self._instantiate_trainer(trainer_config, extra)

    def _progress_bar(self, trainer_config: dict[str, Any], extra: list[Any]) -> list[ProgressBar]:
        """The run's progress display, unless the config names one: a tqdm bar on a terminal,
        else a line every ``--progress_every_n_steps`` steps."""
        configured = trainer_config.get("callbacks") or []
        configured = list(configured) if isinstance(configured, (list, tuple)) else [configured]
        if any(isinstance(c, ProgressBar) for c in configured + extra):
            return []
        every = int(self._get(self.config_init, "progress_every_n_steps", default=DEFAULT_LOG_EVERY_N_STEPS))
        if every < 1:
            raise ValueError(f"--progress_every_n_steps: expected >= 1, got {every}")
        return [progress_bar_for(sys.stdout, every)]


class LastCheckpoint(ModelCheckpoint):
    """Refreshes ``last.ckpt`` every ``every_n_train_steps`` steps (0: never) and when training ends.

    Lightning's own ``on_train_end`` writes ``last.ckpt`` only when no checkpoint was written
    before, so a run that stops between two step or validation triggers (``max_steps``,
    ``max_time``) left a ``last.ckpt`` of an earlier step.
    """

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.global_step != self._last_global_step_saved:
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


def _sys_argv() -> list[str]:
    return sys.argv[1:]


def _dotted(data: Any, prefix: str = "") -> dict[str, Any]:
    """``{"model.tracker_config": ...}`` from nested mappings, without ``init_args`` levels."""
    out: dict[str, Any] = {}
    if not isinstance(data, dict):
        return out
    for key, value in data.items():
        key = str(key)
        if not prefix and key in _SUBCOMMANDS and isinstance(value, dict):
            out.update(_dotted(value))  # a config given before the subcommand nests under it
            continue
        name = prefix if key == "init_args" else (f"{prefix}.{key}" if prefix else key)
        out[name] = value
        out.update(_dotted(value, name))
    return out


def _plain_key(key: str) -> str:
    return ".".join(part for part in key.split(".") if part != "init_args")


def _read_config(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None  # jsonargparse reports an unreadable file itself


def _config_entries(value: str, cwd: Path) -> tuple[Optional[Path], dict[str, Any]]:
    """The folder of the config file ``value`` names and its dotted entries; an inline YAML/JSON
    value (``--data '{...}'``) has no folder: its paths are relative to the working directory."""
    if not value:
        return None, {}
    path = cwd / value
    if path.suffix in (".yaml", ".yml", ".json") and path.is_file():
        return path.parent, _dotted(_read_config(path))
    try:
        return None, _dotted(yaml.safe_load(value))
    except yaml.YAMLError:
        return None, {}


def _path_sources(argv: Sequence[str], cwd: Path) -> dict[str, tuple[Path, str]]:
    """For each :data:`CONFIG_INPUT_PATHS` key set by a config file and not later by the command
    line: the file's folder and the value written there.

    Follows jsonargparse's order (left to right, the last assignment wins): ``--config FILE``
    (and ``--model FILE`` / ``--data FILE`` sub-configs) and ``--key value`` / ``--key=value``.
    """
    wanted = {_plain_key(k): k for k in CONFIG_INPUT_PATHS}
    sources: dict[str, tuple[Path, str]] = {}
    i = 0
    while i < len(argv):
        arg = str(argv[i])
        i += 1
        if not arg.startswith("-"):
            continue
        name, has_value, value = arg.partition("=")
        if not has_value:
            value = str(argv[i]) if i < len(argv) and not str(argv[i]).startswith("--") else ""
            i += 1 if value else 0
        name = "config" if name in ("-c", "--config") else _plain_key(name.lstrip("-"))
        prefix = "" if name == "config" else name
        for plain, key in wanted.items():
            if plain == prefix:
                sources.pop(key, None)  # the value itself, on the command line: relative to the cwd
            elif not prefix or plain.startswith(prefix + "."):
                # a config for the whole run (--config) or for a sub-key (--model FILE), in a
                # file or inline
                folder, entries = _config_entries(value, cwd)
                rest = plain[len(prefix) + 1:] if prefix else plain
                if rest not in entries:
                    continue
                if folder is not None and isinstance(entries[rest], str):
                    sources[key] = (folder, entries[rest])
                else:
                    sources.pop(key, None)
    return sources


def _raised_by_segtrack(err: BaseException) -> Optional[BaseException]:
    """The outermost error in ``err``'s chain raised inside segtrack's own code (a checked input;
    the outermost carries the most context, e.g. the config key a nested check did not know)."""
    package = str(Path(__file__).resolve().parents[1])
    chain: list[BaseException] = []
    current: Optional[BaseException] = err
    while current is not None and current not in chain:
        chain.append(current)
        current = current.__cause__ or current.__context__
    for exc in chain:
        if not isinstance(exc, (ValueError, TypeError, FileNotFoundError)):
            continue
        tb = exc.__traceback__
        last = None
        while tb is not None:
            last, tb = tb, tb.tb_next
        if last is not None and str(Path(last.tb_frame.f_code.co_filename).resolve()).startswith(package):
            return exc
    return None


def _one_line(err: BaseException) -> str:
    """One line for a configuration error: segtrack's own message, else jsonargparse's, condensed."""
    own = _raised_by_segtrack(err)
    if own is not None:
        return " ".join(str(own).split())
    text = str(err)
    match = re.search(r'Parser key "([^"]+)"', text)
    key = match.group(1) if match else None
    unknown = re.search(r"Option '([^']+)' is not accepted", text)
    given = re.search(r"Problem with given class_path '([^']+)'", text)
    if key and unknown:
        accepted = _accepted_options(given.group(1)) if given else []
        hint = f"; expected one of {accepted}" if accepted else ""
        return f"{key}.init_args.{unknown.group(1)}: unknown key{hint}"
    lines = [line.strip(" -") for line in text.splitlines()]
    reasons = [
        line for line in lines
        if line and not line.startswith(("Parser key", "Does not validate against", "Subtypes:", "Errors:",
                                          "Given value", "Problem with given class_path"))
        and not re.fullmatch(r"Expected a <class 'NoneType'>", line)
    ]
    reason = "; ".join(reasons[:2]) if reasons else " ".join(text.split())
    if key:
        return f"{key}: {reason}"
    if reason.startswith("unrecognized arguments"):
        return f"{reason} (train.py fit --help lists the keys)"
    return reason


def _accepted_options(class_path: str) -> list[str]:
    module, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
        return sorted(p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "args", "kwargs"))
    except (ImportError, AttributeError, TypeError, ValueError):
        return []


def _config_stem(config: Any) -> Optional[str]:
    paths = config.get("config") or []
    for path in paths:
        text = str(getattr(path, "relative", None) or getattr(path, "absolute", None) or path)
        if text:
            return Path(text).stem
    return None
