"""What every tracking run writes beside its tracks: the per-sequence sums of ``summary.json`` and
``run.seqmap`` (the frames it covered). Shared by the network runner
(:mod:`segtrack.inference.runner`) and the classic tracker (:mod:`segtrack.classic.runner`); no
torch here.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

from segtrack.data.seqmap import SeqmapEntry, write_seqmap
from segtrack.inference.sources import FrameSource
from segtrack.utils.atomic import atomic_write_text

#: The seqmap of the frames a run covered, written beside its ``<seq>.txt`` files.
RUN_SEQMAP = "run.seqmap"


def input_paths(source: str | os.PathLike | Sequence[FrameSource]) -> list[str | os.PathLike]:
    """The paths a source reads (one path, or each ``FrameSource``'s)."""
    if isinstance(source, (str, os.PathLike)):
        return [source]
    return [s.path for s in source if getattr(s, "path", None) is not None]


def add_sequence(summary: dict[str, Any], name: str, sequence: dict[str, Any]) -> None:
    """Record one sequence's summary and add its frames and car/pedestrian tracks to the run's."""
    summary["sequences"][name] = sequence
    summary["frames"] += sequence["frames"]
    for cls in ("car", "pedestrian"):
        summary["tracks"][cls] += sequence["tracks"][cls]


def finish_run(folder: Path, summary: dict[str, Any], started: float) -> None:
    """Set the run's fps (since ``started``, a ``time.perf_counter()`` value), write
    ``run.seqmap`` when any sequence produced frames, then ``summary.json``, into ``folder``."""
    elapsed = time.perf_counter() - started
    summary["fps"] = summary["frames"] / elapsed if elapsed > 0 else 0.0
    ran = [SeqmapEntry(name, seq["first_frame"], seq["last_frame"])
           for name, seq in summary["sequences"].items() if seq["first_frame"] is not None]
    if ran:
        # The frames this run covered, for `segtrack eval --seqmap OUT/run.seqmap`.
        write_seqmap(folder / RUN_SEQMAP, ran)
        summary["seqmap"] = RUN_SEQMAP
    atomic_write_text(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
