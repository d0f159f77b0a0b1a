"""`bike8d eval`: score a predictions.json against an annotations.json and write metrics.json (SPEC §7).

metrics.json holds the SPEC §7 keys (n, mae.<param>, mae_sym.theta_p, ar3d.iou10/25/50,
recall.<deg>deg<cm>cm, add, ar2d.image.px*, ar2d.crop.px*) plus extra keys (matched, missing,
extra_predictions, outside_split, has_3d, notes, heading, ar3d_kpbox, kpbox_iou_mean, iou3d_mean,
ar2d_keypoints_2d). Per-sample errors go to a separate file for plotting: JSON (a list of records) or
CSV by its extension; by default `<out stem>_per_sample.json` beside --out.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os

from bike8d.atomic import write_text_atomic
from bike8d.errors import Bike8dError
from bike8d.metrics.protocol import evaluate


def read_json(path: str, what: str):
    """Parse a JSON file; a missing or malformed file is a Bike8dError naming it."""
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise Bike8dError(f"{what} {path}: no such file") from None
    except json.JSONDecodeError as e:
        raise Bike8dError(f"{what} {path}: not valid JSON ({e})") from None


def _finite(obj):
    """NaN/inf -> None so that the file is strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: str, obj) -> None:
    write_text_atomic(path, json.dumps(_finite(obj), indent=2, allow_nan=False) + "\n")


def write_per_sample(path: str, records: list[dict]) -> None:
    """Records -> JSON list, or CSV (union of the keys as columns, empty for absent) when path ends .csv."""
    if not path.lower().endswith(".csv"):
        write_json(path, records)
        return
    columns = list(dict.fromkeys(k for r in records for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, restval="")
    w.writeheader()
    for r in records:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def default_per_sample_path(out_path: str) -> str:
    return os.path.splitext(out_path)[0] + "_per_sample.json"


def summary_line(m: dict) -> str:
    """One line with the headline numbers of a metrics dict."""
    fmt = lambda v, f="{:.1f}": "n/a" if v is None else f.format(v)
    parts = [f"n {m['n']}", f"missing {m['missing']}"]
    if m.get("has_3d"):
        parts += [f"mae theta_p {fmt(m['mae']['theta_p'])} deg (sym {fmt(m['mae_sym']['theta_p'])})",
                  f"theta_s {fmt(m['mae']['theta_s'])} deg", f"theta_y {fmt(m['mae']['theta_y'])} deg",
                  f"t_z {fmt(m['mae']['t_z'], '{:.3f}')} m",
                  f"recall 10deg10cm {fmt(m['recall']['10deg10cm'])}%",
                  f"ar3d iou25 {fmt(m['ar3d']['iou25'])}%",
                  f"add {fmt(m['add'], '{:.3f}')} m"]
        if "heading" in m:
            parts.append(f"heading {fmt(m['heading']['mae_deg'])} deg")
    parts += [f"ar2d image px10 {fmt(m['ar2d']['image']['px10'])}%",
              f"crop px10 {fmt(m['ar2d']['crop']['px10'])}%"]
    return ", ".join(parts)


def evaluate_files(gt_path: str, pred_path: str, out_path: str, per_sample: str | None = None,
                   split: str | None = None) -> str:
    """Score predictions against ground truth; write metrics.json and the per-sample errors.

    Args:
        gt_path: annotations.json (SPEC §5). pred_path: predictions.json (SPEC §6).
        out_path: metrics.json to write. per_sample: per-sample errors (.json or .csv); default beside out.
        split: None (the ground truth's splits the predictions cover), "all" or a split name.
    Returns:
        A summary: the headline numbers, the notes (missing predictions, 2D-only ground truth, ...) and
        the files written.
    """
    gt = read_json(gt_path, "ground truth")
    preds = read_json(pred_path, "predictions")
    ev = evaluate(gt, preds, split, gt_source=gt_path, pred_source=pred_path)
    per_sample = per_sample or default_per_sample_path(out_path)
    write_json(out_path, ev.metrics)
    write_per_sample(per_sample, ev.per_sample)
    lines = ["eval: " + summary_line(ev.metrics)] + [f"note: {n}" for n in ev.notes]
    lines.append(f"wrote {out_path} and {per_sample}")
    return "\n".join(lines)
