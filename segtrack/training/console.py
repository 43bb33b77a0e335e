"""What a training run prints: its progress, on a terminal or in a log, and none of Lightning's noise.

- :class:`StepProgressBar`: Lightning's tqdm bar (steps of the epoch, time left, ``train/loss``),
  its length cut to the steps ``trainer.max_steps`` leaves, so a run that stops inside its first
  epoch (the demo) shows its own length and time left, not the epoch's.
- :class:`LogProgressBar`: for output that is not a terminal (CI, ``> file``), where a tqdm bar
  would write a line per refresh: one line every ``every_n_steps`` optimiser steps, e.g.
  ``train: step 1200/2400 [05:02<05:02, 3.97 steps/s] epoch 0, train/loss=0.412``, plus a line
  before and after each validation pass.
- :func:`progress_bar_for` picks one for a stream; :func:`silence_lightning_noise` drops two
  messages Lightning prints on every run that say nothing about it (an advertisement for
  ``litlogger`` and a deprecation inside Lightning's own use of ``torch.utils._pytree``).
"""

from __future__ import annotations

import logging
import math
import re
import sys
import time
import warnings
from typing import Any, Optional, TextIO, Union

from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import ProgressBar, TQDMProgressBar
from tqdm import tqdm

#: Steps between two lines of :class:`LogProgressBar` unless the run says otherwise.
DEFAULT_LOG_EVERY_N_STEPS = 100

# Lightning logs its tip through the rank-zero logger of the package (fabric's when only fabric
# is loaded); the filter matches the tip's opening words only.
_TIP_LOGGERS = ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero")
_TIP_START = "💡 Tip: For seamless cloud logging and experiment tracking, try installing [litlogger]"
_PYTREE_DEPRECATION = re.escape("`isinstance(treespec, LeafSpec)` is deprecated")
_PYTREE_MODULE = r"lightning\.pytorch\.utilities\._pytree"


class _DropLitloggerTip(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(_TIP_START)


_TIP_FILTER = _DropLitloggerTip()


def silence_lightning_noise() -> None:
    """Drop Lightning's ``litlogger`` tip and its ``_pytree`` ``LeafSpec`` FutureWarning.

    Both filters match those exact messages (the warning also only where Lightning's
    ``utilities/_pytree.py`` raises it), so every other message, ours and Lightning's, still
    shows. Calling it again adds nothing.
    """
    for name in _TIP_LOGGERS:
        logger = logging.getLogger(name)
        if _TIP_FILTER not in logger.filters:
            logger.addFilter(_TIP_FILTER)
    # filterwarnings replaces an identical filter instead of adding a second one.
    warnings.filterwarnings("ignore", message=_PYTREE_DEPRECATION, category=FutureWarning, module=_PYTREE_MODULE)


class StepProgressBar(TQDMProgressBar):
    """Lightning's tqdm bar, cut to the steps the run has left when ``max_steps`` ends it first."""

    @property
    def total_train_batches(self) -> Union[int, float]:
        total = super().total_train_batches
        trainer = self.trainer
        if trainer.max_steps is not None and trainer.max_steps > 0:
            left = (trainer.max_steps - trainer.global_step) * max(1, int(trainer.accumulate_grad_batches))
            total = min(total, max(0, left))
        return total


class LogProgressBar(ProgressBar):
    """One short line every ``every_n_steps`` optimiser steps, and at the run's last step.

    The line gives the step and the run's total (``trainer.estimated_stepping_batches``: the
    ``max_steps`` or ``max_epochs`` limit, whichever comes first), the time since the run started
    and the time left at the rate so far (validation passes included), the epoch, and the
    metrics the module shows in a progress bar (``train/loss``, after a validation the
    ``val/sMOTSA`` of each class). ``stream`` defaults to ``sys.stdout`` at the time of writing,
    where Lightning's tqdm bar writes.
    """

    def __init__(self, every_n_steps: int = DEFAULT_LOG_EVERY_N_STEPS, stream: Optional[TextIO] = None) -> None:
        super().__init__()
        if every_n_steps < 1:
            raise ValueError(f"LogProgressBar: every_n_steps must be >= 1, got {every_n_steps}")
        self.every_n_steps = int(every_n_steps)
        self._stream = stream
        self._enabled = True
        self._started = 0.0
        self._first_step = 0
        self._total: Optional[int] = None
        self._last_step = -1
        self._val_started = 0.0

    # ------------------------------------------------------------------ ProgressBar interface
    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    def print(self, *args: Any, **kwargs: Any) -> None:
        if self._enabled:
            print(*args, file=self._stream or sys.stdout, flush=True, **kwargs)

    # ------------------------------------------------------------------ training
    def on_train_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._started = time.monotonic()
        self._first_step = self._last_step = int(trainer.global_step)
        total = float(trainer.estimated_stepping_batches)
        self._total = int(total) if math.isfinite(total) else None

    def on_train_batch_end(self, trainer: Trainer, pl_module: LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        step = int(trainer.global_step)
        if step != self._last_step and (step % self.every_n_steps == 0 or step == self._total):
            self._print_step(trainer, pl_module, step)

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        # A run stopped by max_time or a callback between two lines still says where it ended.
        step = int(trainer.global_step)
        if step != self._last_step:
            self._print_step(trainer, pl_module, step)

    def _print_step(self, trainer: Trainer, pl_module: LightningModule, step: int) -> None:
        self._last_step = step
        elapsed = time.monotonic() - self._started
        done = step - self._first_step
        rate = done / elapsed if elapsed > 0 and done > 0 else None
        # without a known total (only max_time ends the run) there is no time left to give
        layout = "step {n_fmt}/{total_fmt} [{elapsed}<{remaining}" if self._total else "step {n_fmt} [{elapsed}"
        meter = tqdm.format_meter(step, self._total, elapsed, rate=rate, bar_format=layout)
        speed = "?" if rate is None else (f"{rate:.2f} steps/s" if rate >= 1 else f"{1 / rate:.2f} s/step")
        self.print(f"train: {meter}, {speed}] epoch {trainer.current_epoch}{self._metrics(trainer, pl_module)}")

    # ------------------------------------------------------------------ validation
    def on_validation_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.sanity_checking:
            return
        self._val_started = time.monotonic()
        batches = trainer.num_val_batches
        total = sum(batches) if isinstance(batches, list) else batches
        self.print(f"validation: step {trainer.global_step}, {_count(total)} batch(es)")

    def on_validation_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.sanity_checking:
            return
        seconds = tqdm.format_interval(time.monotonic() - self._val_started)
        shown = self._metrics(trainer, pl_module, prefix="val/")
        self.print(f"validation: step {trainer.global_step} done in {seconds}{shown}")

    def _metrics(self, trainer: Trainer, pl_module: LightningModule, prefix: str = "") -> str:
        shown = {k: v for k, v in self.get_metrics(trainer, pl_module).items() if k != "v_num" and k.startswith(prefix)}
        return "".join(f", {k}={tqdm.format_num(v) if isinstance(v, (int, float)) else v}" for k, v in shown.items())


def _count(value: Union[int, float]) -> str:
    return str(int(value)) if math.isfinite(value) else "?"


def progress_bar_for(stream: TextIO, every_n_steps: int = DEFAULT_LOG_EVERY_N_STEPS) -> ProgressBar:
    """:class:`StepProgressBar` when ``stream`` is a terminal, else :class:`LogProgressBar`."""
    isatty = getattr(stream, "isatty", None)
    try:
        terminal = bool(isatty()) if callable(isatty) else False
    except (OSError, ValueError):  # a closed or detached stream
        terminal = False
    return StepProgressBar() if terminal else LogProgressBar(every_n_steps)
