#!/usr/bin/env python
"""Train segtrack from a YAML config: ``python train.py fit --config configs/<name>.yaml``.

LightningCLI sub-commands and overrides work as usual (``--trainer.max_epochs 3``,
``--model.init_args.lr 1e-4``, ``--ckpt_path last`` to resume the run in
``checkpoints/<run_name>/``). See ``segtrack/training/cli.py``.
"""

from __future__ import annotations

import sys

from segtrack.training.callbacks import NonFiniteLossError
from segtrack.training.checkpoint import CheckpointError


def main(argv: list[str] | None = None) -> int:
    from segtrack.training.cli import SegTrackCLI

    try:
        SegTrackCLI(args=argv)
    except NonFiniteLossError as err:
        print(f"train.py: training stopped: {err}; no checkpoint was written from this state", file=sys.stderr)
        return 1
    except (CheckpointError, FileNotFoundError) as err:
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
