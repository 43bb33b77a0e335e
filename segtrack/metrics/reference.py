"""Run TrackEval (``trackeval==1.3.0``, optional) on the same inputs, for parity tests and benchmarks.

TrackEval reads files in its own layout; :func:`write_trackeval_layout` writes it (ground truth in
``gt/label_02/<seq>.txt``, results in ``trackers/segtrack/data/<seq>.txt``) and
:func:`run_trackeval` runs its KittiMOTS dataset with HOTA, CLEAR and Identity in-process and
returns a report in segtrack's layout (:mod:`segtrack.metrics.report`), so the two compare key by
key. Nothing here is used by :func:`segtrack.metrics.evaluate`.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

from segtrack.data import MotsSequence, write_mots_txt
from segtrack.metrics.report import build_report

TRACKER = "segtrack"


def trackeval_available() -> bool:
    try:
        import trackeval  # noqa: F401
    except ImportError:
        return False
    return True


def write_trackeval_layout(
    root: str | os.PathLike, gt: dict[str, MotsSequence], results: dict[str, MotsSequence]
) -> tuple[Path, Path]:
    """Write ``gt`` and ``results`` (same sequence names) under ``root``; return (gt, trackers) folders."""
    root = Path(root)
    gt_dir, trackers_dir = root / "gt", root / "trackers"
    for name, seq in gt.items():
        write_mots_txt(gt_dir / "label_02" / f"{name}.txt", seq)
    for name, seq in results.items():
        write_mots_txt(trackers_dir / TRACKER / "data" / f"{name}.txt", seq)
    return gt_dir, trackers_dir


def run_trackeval(
    gt_dir: str | os.PathLike,
    trackers_dir: str | os.PathLike,
    seq_lengths: dict[str, int],
    classes: tuple[str, ...] = ("car", "pedestrian"),
) -> dict:
    """TrackEval's numbers for the layout written by :func:`write_trackeval_layout`, as a report.

    Raises ``ImportError`` when trackeval is not installed and ``RuntimeError`` when it fails.
    """
    import trackeval

    eval_config = trackeval.Evaluator.get_default_eval_config()
    eval_config.update(
        PRINT_RESULTS=False, PRINT_CONFIG=False, TIME_PROGRESS=False, OUTPUT_SUMMARY=False,
        OUTPUT_DETAILED=False, PLOT_CURVES=False, LOG_ON_ERROR=None, USE_PARALLEL=False,
    )
    dataset_config = trackeval.datasets.KittiMOTS.get_default_dataset_config()
    dataset_config.update(
        GT_FOLDER=str(gt_dir), TRACKERS_FOLDER=str(trackers_dir), TRACKERS_TO_EVAL=[TRACKER],
        CLASSES_TO_EVAL=list(classes), SEQ_INFO=dict(seq_lengths), PRINT_CONFIG=False,
    )
    # TrackEval prints progress to stdout; keep the caller's output clean.
    with contextlib.redirect_stdout(io.StringIO()):
        evaluator = trackeval.Evaluator(eval_config)
        dataset = trackeval.datasets.KittiMOTS(dataset_config)
        metrics = [
            trackeval.metrics.HOTA(),
            trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
            trackeval.metrics.Identity({"PRINT_CONFIG": False}),
        ]
        output, messages = evaluator.evaluate([dataset], metrics)
    message = messages["KittiMOTS"][TRACKER]
    if message != "Success":
        raise RuntimeError(f"TrackEval failed: {message}")
    res = output["KittiMOTS"][TRACKER]

    def flatten(by_metric: dict) -> dict:
        raw: dict = {}
        for metric in ("HOTA", "CLEAR", "Identity"):
            raw.update(by_metric[metric])
        count = by_metric["Count"]
        raw.update({"GT_Dets": count["GT_Dets"], "GT_IDs": count["GT_IDs"], "Dets": count["Dets"], "IDs": count["IDs"]})
        return raw

    combined = {cls: flatten(res["COMBINED_SEQ"][cls]) for cls in classes}
    per_sequence = {seq: {cls: flatten(res[seq][cls]) for cls in classes} for seq in seq_lengths}
    return build_report(combined, per_sequence)
