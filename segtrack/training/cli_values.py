"""Values as the training CLI hands them over, made plain.

LightningCLI (jsonargparse) may pass a nested config section as a ``Namespace``, a list as a
tuple and a path as a ``Path``; the training module stores what it receives in checkpoints,
which must hold plain dicts, lists and strings (``torch.load(weights_only=True)`` reads nothing
else).
"""

from __future__ import annotations

import os
from typing import Any


def to_plain(value: Any) -> Any:
    """Turn jsonargparse Namespaces / tuples / Paths into plain dicts, lists and strings."""
    if hasattr(value, "as_dict") and callable(value.as_dict):
        value = value.as_dict()
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value
