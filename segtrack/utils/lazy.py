"""Package attributes imported on first use (PEP 562), for packages whose import must stay light.

``segtrack.deploy`` must not import the network code when the exported-model runner imports it,
and ``segtrack.inference`` must not import torch when a command only declares its options.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping, Sequence


def lazy_attributes(package: str, modules: Mapping[str, Sequence[str]]) -> tuple[Callable[[str], Any], list[str]]:
    """``(__getattr__, __all__)`` for ``package``: each name listed under a module path in
    ``modules`` is imported from that module the first time ``package.name`` is read."""
    home = {name: module for module, names in modules.items() for name in names}

    def __getattr__(name: str) -> Any:
        if name in home:
            return getattr(importlib.import_module(home[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__, sorted(home)
