"""The body evaluation's Markdown tables and JSON clean-up (numpy only)."""

from __future__ import annotations

import math
from typing import Any

from dsposer_ros.evaluation.body_metrics import ROW_KEYS

_HEADERS = {
    "mpjpe_cm": "MPJPE cm",
    "mpjve_cm_s": "MPJVE cm/s",
    "mpjre_deg": "MPJRE deg",
    "jitter": "Jitter 10²m/s³",
    "hand_pe_cm": "Hand PE cm",
    "upper_pe_cm": "Upper PE cm",
    "lower_pe_cm": "Lower PE cm",
}


def finite_or_none(x: Any) -> Any:
    """JSON without NaN / inf (strict parsers reject them): such values become null."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _cell(row: dict, key: str) -> str:
    v, ci = row.get(key), row.get(f"{key}_ci95")
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if ci is None or (isinstance(ci, float) and not math.isfinite(ci)):
        return f"{v:.2f}"
    return f"{v:.2f} ± {ci:.2f}"


def _gap(row: dict) -> str:
    g = row.get("gap_recovered")
    return "-" if g is None or not math.isfinite(g) else f"{100 * g:.0f}%"


def rows_markdown(rows: dict[str, dict]) -> list[str]:
    head = "| row | " + " | ".join(_HEADERS[k] for k in ROW_KEYS) + " | gap recovered | jitter GT |"
    lines = [head, "|" + "---|" * (len(ROW_KEYS) + 3)]
    for name, row in rows.items():
        cells = " | ".join(_cell(row, k) for k in ROW_KEYS)
        gt = row.get("jitter_gt")
        gt_s = "-" if gt is None or not math.isfinite(gt) else f"{gt:.2f}"
        lines.append(f"| {name} | {cells} | {_gap(row)} | {gt_s} |")
    return lines


def to_markdown(result: dict) -> str:
    lines = [
        "# Body generation (DSPoser Table 1 setting)",
        "",
        f"Main model `{result['generator']}` (kind {result['generator_kind']}), regressor "
        f"`{result['regressor']}`, imputer `{result['imputer']}`, VQ-VAE `{result['vqvae']}`; "
        f"windows of {result['window']} frames, stride {result['stride']}, 95% CI over takes. "
        "Gap recovered = (head_only - row) / (head_only - dense_hands) MPJPE.",
        "",
        f"## Split {result['split']}, {result['paper_regime']} (the paper's setting): "
        f"{result['windows']} windows, hand visible on {100 * result['hand_visible_share']:.1f}% "
        "of frames",
        "",
        *rows_markdown(result["rows"]),
    ]
    for name, why in result.get("skipped_rows", {}).items():
        lines += ["", f"Row `{name}` skipped: {why}"]
    for title, key in (("Visibility regime", "by_regime"), ("Subset", "by_subset")):
        for name, cell in result.get(key, {}).items():
            share = cell.get("hand_visible_share")
            share_s = "-" if share is None or not math.isfinite(share) else f"{100 * share:.1f}%"
            lines += [
                "",
                f"## {title} {name}: {cell.get('windows', '-')} windows, hand visible on "
                f"{share_s} of frames",
                "",
                *rows_markdown(cell["rows"]),
            ]
    return "\n".join(lines) + "\n"
