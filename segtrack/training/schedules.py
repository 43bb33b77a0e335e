"""The optimiser and the learning-rate schedule of a training run, both functions of the step.

:func:`build_optimizer` makes Adam (Track R-CNN), AdamW or SGD; :func:`lr_factor_fn` is the
multiplier of the base learning rate at each optimiser step for ``LambdaLR``. No schedule reads
the wall clock, so two runs of one config, and a run resumed from a checkpoint, follow the same
learning rates (``trainer.max_time`` only stops a run).
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import torch

OPTIMIZERS = ("adam", "adamw", "sgd")
LR_SCHEDULES = ("constant", "step", "cosine")


def check_optimization(optimizer: str, lr_schedule: str, lr: float) -> None:
    """Raise ``ValueError`` naming the ``model.init_args`` key of a bad optimiser, schedule or rate."""
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"model.init_args.optimizer: expected one of {OPTIMIZERS}, got {optimizer!r}")
    if lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"model.init_args.lr_schedule: expected one of {LR_SCHEDULES}, got {lr_schedule!r}")
    if not (lr > 0 and math.isfinite(lr)):
        raise ValueError(f"model.init_args.lr: expected a positive learning rate, got {lr!r}")


def use_fused_adam(params: Sequence[torch.nn.Parameter], precision: str) -> Optional[bool]:
    """Adam's fused kernel when training on the CPU: one kernel for all tensors instead of a loop
    over them; for the demo's 116 tensors the optimiser step takes 3.2 instead of 14.2 ms and the
    whole training step is 1.06x faster (``bench/train_step.py``). Elsewhere torch's default
    (foreach on CUDA); not under mixed precision (``16-mixed`` or ``bf16-mixed``), where
    Lightning's AMP plugin refuses gradient clipping with a fused optimiser (which could unscale
    internally). ``precision`` is the trainer's precision setting."""
    if "mixed" in precision or precision.startswith("16") or not params:
        return None
    return True if all(p.device.type == "cpu" and p.dtype == torch.float32 for p in params) else None


def build_optimizer(
    name: str,
    params: Sequence[torch.nn.Parameter],
    lr: float,
    weight_decay: float,
    momentum: float,
    fused: Optional[bool],
) -> torch.optim.Optimizer:
    """``adam`` or ``adamw`` (``fused`` as :func:`use_fused_adam` says), or ``sgd`` with ``momentum``."""
    if name == "adam":
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=fused)
    if name == "adamw":
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=fused)
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum, weight_decay=weight_decay)
    raise ValueError(f"model.init_args.optimizer: expected one of {OPTIMIZERS}, got {name!r}")


def lr_factor_fn(
    schedule: str,
    warmup_steps: int,
    milestones: list[int],
    gamma: float,
    min_ratio: float,
    total_steps: int,
) -> Callable[[int], float]:
    """The multiplier of the base learning rate at optimiser step ``s`` (for ``LambdaLR``).

    ``step``: times ``gamma`` at each of ``milestones``; ``cosine``: from 1 to ``min_ratio`` at
    step ``total_steps - 1``; ``constant``: 1. A linear warm-up from 0.1 over ``warmup_steps``
    multiplies any of them. A pure function of the step.
    """

    def factor(step: int) -> float:
        if schedule == "step":
            value = gamma ** sum(1 for m in milestones if step >= m)
        elif schedule == "cosine":
            progress = min(1.0, step / max(1, total_steps - 1))
            value = min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))
        else:
            value = 1.0
        if warmup_steps > 0 and step < warmup_steps:
            value *= 0.1 + 0.9 * step / warmup_steps
        return value

    return factor


def build_scheduler(
    optimizer: torch.optim.Optimizer,
    schedule: str,
    warmup_steps: int,
    milestones: list[int],
    gamma: float,
    min_ratio: float,
    total_steps: int,
) -> torch.optim.lr_scheduler.LambdaLR:
    """``LambdaLR`` over :func:`lr_factor_fn`; Lightning steps it after every optimiser step."""
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_factor_fn(schedule, warmup_steps, milestones, gamma, min_ratio, total_steps))
