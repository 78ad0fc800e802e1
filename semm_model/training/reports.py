"""The evaluation's reports: its figures as a Markdown table, its picture grid as a PNG, and its result made
JSON-ready."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import SEMMError
from .metrics import CONTRAST_REGIONS, finite_mean

_COLUMNS = (
    ("contrast", "contrast_overall"), ("contrast (others' mean)", "reference_contrast_overall"),
    ("contrast band", "contrast_feature_band"), ("band (others' mean)", "reference_contrast_feature_band"),
    ("contrast skin", "contrast_skin"), ("skin (others' mean)", "reference_contrast_skin"),
    ("recon LPIPS", "recon_lpips"), ("recon L1", "recon_l1"),
    ("edit LPIPS (neutral)", "edit_lpips_from_neutral"), ("static LPIPS (neutral)", "static_lpips_from_neutral"),
    ("edit L1 (neutral)", "edit_l1_from_neutral"), ("static L1 (neutral)", "static_l1_from_neutral"),
    ("change corr (old)", "change_correlation"), ("change corr (old, others' mean)", "reference_change_correlation"),
    ("edit LPIPS (all)", "edit_lpips_all"), ("static LPIPS (all)", "static_lpips_all"),
    ("age monotonic", "age_monotonic"), ("line F1", "line_f1"), ("line F1 (DF)", "line_f1_distance_field"),
    ("line F1 (static)", "line_f1_static"),
)


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.4f}"


def markdown_table(result: dict) -> str:
    """The per-subject and overall figures as a Markdown table."""
    lines = ["| subject | " + " | ".join(c for c, _ in _COLUMNS) + " |", "|---" * (len(_COLUMNS) + 1) + "|"]
    for s, r in result["per_subject"].items():
        lines.append(f"| {s} | " + " | ".join(_cell(r.get(k)) for _, k in _COLUMNS) + " |")
    lines.append("| **overall** | " + " | ".join(_cell(result.get(k)) for _, k in _COLUMNS) + " |")
    per: dict[str, list[dict]] = {}
    for r in result["per_subject"].values():
        for e, v in r.get("per_expression_from_neutral", {}).items():
            per.setdefault(e, []).append({**v, **r.get("per_expression_contrast", {}).get(e, {})})
    if per:
        keys = [k for region in CONTRAST_REGIONS for k in (region, f"reference_{region}")]
        keys += ["change_correlation", "reference_change_correlation"]
        lines += ["", "| expression | contrast | others' mean | band | others' mean | skin | others' mean "
                  "| change corr (old) | others' mean |", "|---" + "|---:" * len(keys) + "|"]
        lines += [f"| {e} | " + " | ".join(_cell(finite_mean(x.get(k) for x in v)) for k in keys) + " |"
                  for e, v in per.items()]
    procedural = [k for k in ("procedural_change_correlation", "procedural_population_change_correlation")
                  if k in result]
    if procedural:
        lines += ["", "| unseen procedural identities, against the teacher's exact change | |", "|---|---:|"]
        lines += [f"| {k.replace('_', ' ')} | {_cell(result[k])} |" for k in procedural]
    return "\n".join(lines) + "\n"


def write_grid(path: Path, grid: list[list[tuple[str, np.ndarray]]]) -> None:
    """One row per subject: neutral input, then (prediction, real) for a few expressions; 0.5 + d, clipped."""

    grid = [row for row in grid if row]
    if not grid:
        return
    width = max(len(row) for row in grid)
    size, header = 256, 20
    canvas = np.full((len(grid) * (size + header), width * size), 255, np.uint8)
    for r, row in enumerate(grid):
        for c, (label, tile) in enumerate(row):
            y, x = r * (size + header), c * size
            canvas[y + header:y + header + size, x:x + size] = np.clip((0.5 + tile) * 255, 0, 255).astype(np.uint8)
            cv2.putText(canvas, label, (x + 4, y + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 0, 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), canvas):
        raise SEMMError(f"could not write {path}")


def json_ready(value):
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
