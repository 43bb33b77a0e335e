"""What a training run prints: progress lines in logs, the tqdm bar's length on a terminal, and
Lightning's two noisy messages dropped (and only those)."""

from __future__ import annotations

import io
import logging
import re
import warnings
from pathlib import Path

import pytest
import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.utilities import rank_zero_info
from torch.utils.data import DataLoader

from segtrack.synth import generate_procedural
from segtrack.training.cli import ConfigError, SegTrackCLI
from segtrack.training.console import LogProgressBar, StepProgressBar, progress_bar_for, silence_lightning_noise

REPO = Path(__file__).resolve().parents[1]


class _Regression(LightningModule):
    """A one-weight regression: its loss falls, its validation logs one fixed number."""

    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(2, 1)

    def training_step(self, batch: torch.Tensor, batch_idx: int) -> torch.Tensor:
        loss = (self.layer(batch) - 1.0).pow(2).mean()
        self.log("train/loss", loss, prog_bar=True)
        return loss

    def validation_step(self, batch: torch.Tensor, batch_idx: int) -> None:
        self.log("val/score", 42.0, prog_bar=True)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.01)


def _fit(bar: object, max_steps: int, batches: int = 20, val_every: int | None = None) -> Trainer:
    torch.manual_seed(0)
    data = DataLoader(torch.randn(batches, 2), batch_size=1)
    trainer = Trainer(max_steps=max_steps, max_epochs=100, callbacks=[bar], logger=False, enable_checkpointing=False,
                      enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0,
                      val_check_interval=val_every, limit_val_batches=2, check_val_every_n_epoch=None if val_every else 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trainer.fit(_Regression(), data, DataLoader(torch.randn(2, 2), batch_size=1) if val_every else None)
    return trainer


def test_log_progress_prints_a_line_every_n_steps_and_at_the_last() -> None:
    out = io.StringIO()
    _fit(LogProgressBar(every_n_steps=3, stream=out), max_steps=7, val_every=6)
    lines = out.getvalue().splitlines()
    # steps 3, 6 and the last (7) of the run's total, not of the 20-batch epoch; the validation
    # pass at step 6 between them; nothing per step
    assert len(lines) == 5, lines
    train = [lines[0], lines[1], lines[4]]
    assert [re.search(r"^train: step (\d+)/(\d+) ", line).groups() for line in train] == [("3", "7"), ("6", "7"), ("7", "7")]
    for line in train:
        assert re.search(r"\[\d\d:\d\d<\d\d:\d\d, [\d.]+ (steps/s|s/step)\] epoch 0, train/loss=[\d.]+", line), line
    assert lines[2] == "validation: step 6, 2 batch(es)"
    assert re.fullmatch(r"validation: step 6 done in 00:\d\d, val/score=42", lines[3]), lines[3]
    # after a validation the train lines also show its numbers (as Lightning's bar does)
    assert "val/score" not in lines[1] and lines[4].endswith(", val/score=42")


def test_log_progress_refuses_a_zero_interval() -> None:
    with pytest.raises(ValueError, match="every_n_steps must be >= 1, got 0"):
        LogProgressBar(every_n_steps=0)


def test_terminal_bar_counts_the_steps_max_steps_leaves() -> None:
    bar = StepProgressBar()
    _fit(bar, max_steps=5, batches=20)
    # Lightning's own bar would count the 20 batches of the epoch that max_steps cuts short.
    assert bar.train_progress_bar.total == 5 and bar.train_progress_bar.n == 5


class _Stream(io.StringIO):
    def __init__(self, terminal: bool) -> None:
        super().__init__()
        self.terminal = terminal

    def isatty(self) -> bool:
        return self.terminal


def test_progress_bar_for_a_terminal_or_a_log() -> None:
    assert isinstance(progress_bar_for(_Stream(True)), StepProgressBar)
    log = progress_bar_for(_Stream(False), every_n_steps=25)
    assert isinstance(log, LogProgressBar) and log.every_n_steps == 25
    closed = io.StringIO()
    closed.close()  # isatty() on a closed stream raises ValueError: treated as a log
    assert isinstance(progress_bar_for(closed), LogProgressBar)


def test_lightning_noise_is_silenced_and_nothing_else() -> None:
    from lightning.pytorch.utilities._pytree import _tree_flatten

    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append  # type: ignore[method-assign]
    tip_logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    tip_logger.addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            silence_lightning_noise()
            silence_lightning_noise()  # idempotent
            _tree_flatten(1.0)  # Lightning builds a LeafSpec here: torch's FutureWarning
            warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated (our own code)", FutureWarning)
            Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                    accelerator="cpu")
            rank_zero_info("segtrack: a message of ours")
    finally:
        tip_logger.removeHandler(handler)
    messages = [str(w.message) for w in caught if issubclass(w.category, FutureWarning)]
    assert messages == ["`isinstance(treespec, LeafSpec)` is deprecated (our own code)"]
    logged = [r.getMessage() for r in records]
    assert "segtrack: a message of ours" in logged
    assert not any("litlogger" in m for m in logged)
    assert any("GPU available" in m for m in logged)  # Lightning's other messages still show
    assert sum(f is not None and type(f).__name__ == "_DropLitloggerTip" for f in tip_logger.filters) == 1


def test_cli_progress_interval_must_be_positive(tmp_path: Path) -> None:
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=4, height=64, width=96)
    with pytest.raises(ConfigError, match=r"^--progress_every_n_steps: expected >= 1, got 0$"):
        SegTrackCLI(args=["fit", "--config", str(REPO / "configs" / "demo.yaml"), "--data.init_args.root", str(root),
                          "--data.init_args.generate_procedural", "null", "--trainer.logger", "false",
                          "--checkpoint_root", str(tmp_path / "ckpt"), "--progress_every_n_steps", "0"])
