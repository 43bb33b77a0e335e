"""MOTS evaluation entry points: :func:`evaluate` (in memory) and :func:`evaluate_dirs` (folders).

Both return the report of :mod:`segtrack.metrics.report`. No global state: each call reads,
checks and scores its inputs; sequences are independent, so with ``workers > 1`` they are scored
in a process pool (the parent only combines the per-sequence counts).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Iterable

from segtrack.data import CLASS_IDS, DatasetLayoutError, MotsSequence, read_mots_txt, read_seqmap
from segtrack.data.validation import check_frame_base, validate_sequence
from segtrack.metrics import clear_mots, hota, identity
from segtrack.metrics.matching import check_iou_rule, prepare_sequence
from segtrack.metrics.report import build_report

EVAL_CLASSES = ("car", "pedestrian")
#: Which frames of a seqmap's sequence are scored (see :func:`evaluate_dirs`).
FRAME_RULES = ("all", "seqmap")


def _class_map(classes: Iterable[str]) -> dict[str, int]:
    classes = list(classes)
    if not classes:
        raise ValueError("classes: give at least one of car, pedestrian")
    unknown = [c for c in classes if c not in EVAL_CLASSES]
    if unknown:
        raise ValueError(f"classes: unknown class(es) {', '.join(unknown)}; expected car and/or pedestrian")
    return {c: CLASS_IDS[c] for c in dict.fromkeys(classes)}


def evaluate_sequence(
    gt: MotsSequence,
    results: MotsSequence,
    num_timesteps: int,
    classes: dict[str, int],
    iou_rule: str = "trackeval",
    frame_base: int = 0,
) -> dict[str, dict]:
    """Check and score one sequence: ``{class: raw fields}`` (TrackEval names, fractions).

    Both sides go through :func:`segtrack.data.validation.validate_sequence` (frames inside
    ``0..num_timesteps-1``, one image size, the results' equal to the ground truth's, unique ids
    and disjoint masks per frame, well-formed RLE); matching reuses the masks it decoded.
    """
    gt_masks = validate_sequence(gt, num_frames=num_timesteps, role="ground truth", frame_base=frame_base)
    results_masks = validate_sequence(
        results, num_frames=num_timesteps, role="results", frame_base=frame_base, image_size=gt_masks.image_size
    )
    prepared = prepare_sequence(
        gt, results, num_timesteps, classes, iou_rule, gt_masks=gt_masks, results_masks=results_masks
    )
    out: dict[str, dict] = {}
    for name, data in prepared.items():
        raw: dict = {}
        raw.update(clear_mots.clear_sequence(data, iou_rule))
        raw.update(hota.hota_sequence(data))
        raw.update(identity.identity_sequence(data, iou_rule))
        raw.update(
            {"GT_Dets": data.num_gt_dets, "GT_IDs": data.num_gt_ids, "Dets": data.num_tracker_dets, "IDs": data.num_tracker_ids}
        )
        out[name] = raw
    return out


def combine(per_sequence: dict[str, dict[str, dict]], classes: Iterable[str]) -> dict[str, dict]:
    """Combine per-sequence raw fields into one raw result per class."""
    combined: dict[str, dict] = {}
    for cls in classes:
        by_seq = {seq: res[cls] for seq, res in per_sequence.items()}
        raw: dict = {}
        raw.update(clear_mots.combine_sequences(by_seq))
        raw.update(hota.combine_sequences(by_seq))
        raw.update(identity.combine_sequences(by_seq))
        for f in ("GT_Dets", "GT_IDs", "Dets", "IDs"):
            raw[f] = sum(r[f] for r in by_seq.values())
        combined[cls] = raw
    return combined


def _run(tasks: list[tuple], func, workers: int) -> list[dict]:
    """Call ``func(*task[:-1])`` per task (the last item is a size, used to order the pool)."""
    if workers <= 1 or len(tasks) <= 1:
        return [func(*t[:-1]) for t in tasks]
    # Largest sequences first so that the pool's last task is a short one.
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i][-1])
    results: list[dict | None] = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        futures = {i: pool.submit(func, *tasks[i][:-1]) for i in order}
        for i, fut in futures.items():
            results[i] = fut.result()
    return results  # type: ignore[return-value]


def evaluate(
    gt: dict[str, MotsSequence],
    results: dict[str, MotsSequence],
    seq_lengths: dict[str, int],
    classes: Iterable[str] = EVAL_CLASSES,
    iou_rule: str = "trackeval",
    *,
    allow_missing: bool = False,
    workers: int = 1,
) -> dict:
    """Score ``results`` against ``gt`` on the sequences of ``seq_lengths`` (name -> frames).

    Frames are 0-based; sequence ``s`` has frames ``0..seq_lengths[s]-1`` (for a KITTI seqmap,
    ``last_frame + 1``, as TrackEval counts them). A sequence missing from ``results`` is an
    error, or scored as empty with ``allow_missing``. Returns the report dict (ratios 0-100,
    counts int). Raises ``MotsFormatError`` (a ``ValueError``) for invalid input.
    """
    check_iou_rule(iou_rule)
    class_map = _class_map(classes)
    tasks = []
    for name, length in seq_lengths.items():
        if name not in gt:
            raise ValueError(f"ground truth has no sequence {name!r} (sequences: {', '.join(sorted(gt)) or 'none'})")
        if name not in results:
            if not allow_missing:
                raise ValueError(f"results have no sequence {name!r}; pass allow_missing=True to score it as empty")
            res_seq = MotsSequence(name=name)
        else:
            res_seq = results[name]
        tasks.append((gt[name], res_seq, int(length), class_map, iou_rule, 0, len(gt[name]) + len(res_seq)))
    scored = _run(tasks, evaluate_sequence, workers)
    per_sequence = dict(zip(seq_lengths, scored))
    return build_report(combine(per_sequence, class_map), per_sequence)


def _gt_file(gt_dir: Path, seq: str) -> Path:
    for candidate in (gt_dir / "instances_txt" / f"{seq}.txt", gt_dir / f"{seq}.txt"):
        if candidate.is_file():
            return candidate
    raise DatasetLayoutError(
        f"{gt_dir}: no ground truth for sequence {seq} (looked for {gt_dir / 'instances_txt' / (seq + '.txt')} "
        f"and {gt_dir / (seq + '.txt')})"
    )


def from_frame(seq: MotsSequence, first: int) -> MotsSequence:
    """``seq`` without its frames before ``first`` (0-based)."""
    return MotsSequence(name=seq.name, frames={f: objs for f, objs in seq.frames.items() if f >= first}, path=seq.path)


def _score_files(
    gt_path: str,
    res_path: str | None,
    name: str,
    length: int,
    classes: dict[str, int],
    iou_rule: str,
    frame_base: int,
    first_frame: int = 0,
) -> dict:
    gt = read_mots_txt(gt_path, frame_base=frame_base, validate=False, name=name)
    if res_path is None:
        res = MotsSequence(name=name)
    else:
        res = read_mots_txt(res_path, frame_base=frame_base, validate=False, name=name)
    for seq, role in ((gt, "ground truth"), (res, "results")):
        check_frame_base(seq, (first_frame, length - 1), frame_base, role)  # a 1-based file read from 0
    if first_frame > 0:
        # Frames before the range hold no ground truth and no results: they add no TP, FP, FN or
        # ID switch to any metric.
        gt, res = from_frame(gt, first_frame), from_frame(res, first_frame)
    return evaluate_sequence(gt, res, length, classes, iou_rule, frame_base)


# Below this much input (bytes of ground truth and results) a pool costs more than it saves:
# the whole KITTI MOTS val split (about 6 MB) takes well under a second of CPU in one process.
POOL_MIN_BYTES = 2_000_000


def default_workers(total_bytes: int | None = None) -> int:
    """Processes for :func:`evaluate_dirs` when the caller gives none: 1 or 2.

    Two only where a pool pays: at least :data:`POOL_MIN_BYTES` of input and a second core that
    is idle (one-minute load average below ``cores - 1``); more rarely helps, as sequences are
    few and unequal. The choice changes speed only, never the numbers.
    """
    if total_bytes is not None and total_bytes < POOL_MIN_BYTES:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    return 2 if cores >= 2 and load < cores - 1 else 1


def evaluate_dirs(
    gt_dir: str | os.PathLike,
    results_dir: str | os.PathLike,
    seqmap_path: str | os.PathLike,
    classes: Iterable[str] = EVAL_CLASSES,
    iou_rule: str = "trackeval",
    allow_missing: bool = False,
    *,
    frame_base: int = 0,
    workers: int | None = None,
    frames: str = "all",
) -> dict:
    """Score the ``<seq>.txt`` files of ``results_dir`` against ``gt_dir`` on a seqmap's sequences.

    ``gt_dir`` is a folder of ``<seq>.txt`` or a dataset root holding ``instances_txt/``. Sequence
    lengths come from the seqmap (``last_frame + 1 - frame_base`` frames). ``frames="all"``
    scores every frame from ``frame_base`` to the seqmap's last, as TrackEval and mots_tools do
    (they read only the last column); ``frames="seqmap"`` scores only ``first_frame..last_frame``
    (what ``segtrack track --seqmap`` runs). ``frame_base`` is 0 for KITTI MOTS, 1 for
    MOTSChallenge files. ``workers`` (processes over sequences) defaults to
    :func:`default_workers`.
    """
    check_iou_rule(iou_rule)
    if frames not in FRAME_RULES:
        raise ValueError(f"frames: expected one of {', '.join(FRAME_RULES)}, got {frames!r}")
    class_map = _class_map(classes)
    gt_dir, results_dir = Path(gt_dir), Path(results_dir)
    for folder, role in ((gt_dir, "ground-truth"), (results_dir, "results")):
        if folder.is_file():
            raise DatasetLayoutError(f"{folder}: is a file; expected the {role} folder of <seq>.txt files")
        if not folder.is_dir():
            raise DatasetLayoutError(f"{folder}: {role} folder not found")
    entries = read_seqmap(seqmap_path)
    tasks = []
    for e in entries:
        gt_path = _gt_file(gt_dir, e.name)
        res_path: Path | None = results_dir / f"{e.name}.txt"
        if not res_path.is_file():
            if not allow_missing:
                raise FileNotFoundError(f"{res_path}: results file for sequence {e.name} not found (use --allow-missing to score it as empty)")
            res_path = None
        length = e.last_frame + 1 - frame_base
        size = gt_path.stat().st_size + (res_path.stat().st_size if res_path else 0)
        first = e.first_frame - frame_base if frames == "seqmap" else 0
        tasks.append((str(gt_path), None if res_path is None else str(res_path), e.name, length, class_map, iou_rule,
                      frame_base, first, size))
    if workers is None:
        workers = default_workers(sum(t[-1] for t in tasks))
    scored = _run(tasks, _score_files, workers)
    per_sequence = {e.name: s for e, s in zip(entries, scored)}
    return build_report(combine(per_sequence, class_map), per_sequence)
