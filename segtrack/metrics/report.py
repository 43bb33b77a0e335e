"""The evaluation report: JSON layout of ``segtrack eval --json`` and a readable table.

Layout: ``{"car": {...}, "pedestrian": {...}, "sequences": {"0002": {"car": {...}, ...}, ...}}``;
each ``{...}`` maps a metric name to a ratio in percent (0-100, float) or a count (int). HOTA
metrics are the mean over the alpha grid, as TrackEval summarises them.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

# (report name, source field, kind) - kind "ratio" (x100), "count" (int) or "alpha" (mean x100).
FIELDS: tuple[tuple[str, str, str], ...] = (
    ("sMOTSA", "sMOTA", "ratio"),
    ("MOTSA", "MOTA", "ratio"),
    ("MOTSP", "MOTP", "ratio"),
    ("MODSA", "MODA", "ratio"),
    ("MOTSAL", "MOTAL", "ratio"),
    ("Recall", "CLR_Re", "ratio"),
    ("Precision", "CLR_Pr", "ratio"),
    ("MTR", "MTR", "ratio"),
    ("PTR", "PTR", "ratio"),
    ("MLR", "MLR", "ratio"),
    ("IDS", "IDSW", "count"),
    ("TP", "CLR_TP", "count"),
    ("FP", "CLR_FP", "count"),
    ("FN", "CLR_FN", "count"),
    ("MT", "MT", "count"),
    ("PT", "PT", "count"),
    ("ML", "ML", "count"),
    ("Frag", "Frag", "count"),
    ("HOTA", "HOTA", "alpha"),
    ("DetA", "DetA", "alpha"),
    ("AssA", "AssA", "alpha"),
    ("DetRe", "DetRe", "alpha"),
    ("DetPr", "DetPr", "alpha"),
    ("AssRe", "AssRe", "alpha"),
    ("AssPr", "AssPr", "alpha"),
    ("LocA", "LocA", "alpha"),
    ("OWTA", "OWTA", "alpha"),
    ("IDF1", "IDF1", "ratio"),
    ("IDP", "IDP", "ratio"),
    ("IDR", "IDR", "ratio"),
    ("IDTP", "IDTP", "count"),
    ("IDFP", "IDFP", "count"),
    ("IDFN", "IDFN", "count"),
    ("GT_Dets", "GT_Dets", "count"),
    ("GT_IDs", "GT_IDs", "count"),
    ("Dets", "Dets", "count"),
    ("IDs", "IDs", "count"),
)
RATIO_KEYS = tuple(name for name, _, kind in FIELDS if kind != "count")
COUNT_KEYS = tuple(name for name, _, kind in FIELDS if kind == "count")
TABLE_KEYS = ("sMOTSA", "MOTSA", "MOTSP", "HOTA", "DetA", "AssA", "LocA", "IDF1", "TP", "FP", "FN", "IDS", "MT", "PT", "ML", "Frag")


def summarise(raw: dict[str, Any]) -> dict[str, float | int]:
    """Report entries from raw fields (TrackEval names, fractions, HOTA arrays over alpha)."""
    out: dict[str, float | int] = {}
    for name, src, kind in FIELDS:
        value = raw[src]
        if kind == "count":
            out[name] = int(round(float(value)))
        elif kind == "alpha":
            out[name] = float(100.0 * np.mean(value))
        else:
            out[name] = float(100.0 * float(value))
    return out


def build_report(combined: dict[str, dict], per_sequence: dict[str, dict[str, dict]]) -> dict:
    report: dict[str, Any] = {cls: summarise(raw) for cls, raw in combined.items()}
    report["sequences"] = {seq: {cls: summarise(raw) for cls, raw in by_cls.items()} for seq, by_cls in per_sequence.items()}
    return report


def to_json(report: dict) -> str:
    return json.dumps(report, indent=2, sort_keys=False) + "\n"


def format_table(report: dict, keys: tuple[str, ...] = TABLE_KEYS, per_sequence: bool = True) -> str:
    """Fixed-width table: per class, one row per sequence (optional) and a COMBINED row."""
    classes = [k for k in report if k != "sequences"]
    lines: list[str] = []
    header = f"{'':<12}" + "".join(f"{k:>9}" for k in keys)

    def row(label: str, values: dict) -> str:
        cells = []
        for k in keys:
            v = values[k]
            cells.append(f"{v:>9d}" if isinstance(v, int) else f"{v:>9.2f}")
        return f"{label:<12}" + "".join(cells)

    for cls in classes:
        lines.append(f"{cls}")
        lines.append(header)
        if per_sequence:
            for seq, by_cls in report.get("sequences", {}).items():
                lines.append(row(seq, by_cls[cls]))
        lines.append(row("COMBINED", report[cls]))
        lines.append("")
    return "\n".join(lines)
