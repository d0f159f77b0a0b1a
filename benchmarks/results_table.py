"""Markdown table of a run's SPEC §7 metrics next to the paper's and the trivial predictor's.

    python benchmarks/results_table.py --run runs/cpu [--run OTHER ...] [--label NAME ...] --data DATA
        [--out docs/results.md]

Reads each RUN/metrics.json (written by `bike8d train` / `bike8d evaluate`; one column each, named by
--label or the folder) and the first run's train_summary.json; the trivial predictor (every parameter at
its domain centre, kappa_mu keypoints) is scored here.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bike8d.evaluate import trivial_metrics
from bike8d.kinematics.pose import PARAMS
from bike8d.report import PAPER_ADD, PAPER_AR2D, PAPER_AR3D, PAPER_MAE, PAPER_RECALL

# PAPER_NOTES.md: the paper's synthetic validation results, flattened from the report's tables.
PAPER = {
    **{f"mae.{k}": v for k, v in PAPER_MAE.items()},
    **{f"ar3d.{k}": v for k, v in PAPER_AR3D.items()},
    **{f"recall.{k}": v for k, v in PAPER_RECALL.items()},
    "add": PAPER_ADD,
    **{f"ar2d.{s}.{k}": v for s in ("crop", "image") for k, v in PAPER_AR2D[s].items()},
}
ROWS = (
    [f"mae.{p}" for p in PARAMS]
    + ["mae_sym.theta_p"]
    + [k for k in PAPER if not k.startswith("mae.")]
    + [f"ar2d_keypoints_2d.{s}.{t}" for s in ("crop", "image") for t in ("px5", "px10", "px20", "px30")]
)


def get(m: dict, dotted: str):
    for k in dotted.split("."):
        if not isinstance(m, dict) or k not in m:
            return None
        m = m[k]
    return m


def fmt(v) -> str:
    return "" if v is None else (f"{v:.3f}" if abs(v) < 10 else f"{v:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, action="append", help="a folder with metrics.json (repeatable)")
    ap.add_argument("--label", action="append", default=[], help="column name of each --run, in order")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    runs = [Path(r) for r in args.run]
    labels = args.label + [r.name for r in runs[len(args.label) :]]
    ms = [json.loads((r / "metrics.json").read_text()) for r in runs]
    first = runs[0] / "train_summary.json"
    summary = json.loads(first.read_text()) if first.exists() else {}
    triv = trivial_metrics(args.data)
    lines = [
        "| metric | " + " | ".join(labels) + " | trivial (domain centres) | paper |",
        "|---" * (len(runs) + 3) + "|",
    ]
    for r in ROWS:
        cells = " | ".join(fmt(get(m, r)) for m in ms)
        lines.append(f"| {r} | {cells} | {fmt(get(triv, r))} | {fmt(PAPER.get(r))} |")
    lines.append(
        "| n (val samples) | "
        + " | ".join(str(m.get("n")) for m in ms)
        + f" | {triv.get('n')} | 14375 + 4500 |"
    )
    if summary:
        sps = summary["samples"] / max(summary["train_seconds"], 1e-9)
        lines.append("")
        lines.append(
            f"Training: {summary['steps']} steps, {summary['epochs']} epochs, {summary['samples']} samples "
            f"in {summary['train_seconds'] / 60:.1f} min ({sps:.1f} training samples/s, data loading "
            "and validation included)."
        )
    text = "\n".join(lines) + "\n"
    if args.out:
        Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
