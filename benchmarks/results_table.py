"""Markdown table of a run's SPEC §7 metrics next to the paper's and the trivial predictor's.

    python benchmarks/results_table.py --run runs/cpu --data DATA [--out docs/results.md]

Reads RUN/metrics.json (written by `bike8d train` / `bike8d evaluate`) and RUN/train_summary.json;
the trivial predictor (every parameter at its domain centre, kappa_mu keypoints) is scored here.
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
    ap.add_argument("--run", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    run = Path(args.run)
    m = json.loads((run / "metrics.json").read_text())
    summary = (
        json.loads((run / "train_summary.json").read_text()) if (run / "train_summary.json").exists() else {}
    )
    triv = trivial_metrics(args.data)
    lines = ["| metric | this run | trivial (domain centres) | paper |", "|---|---|---|---|"]
    for r in ROWS:
        lines.append(f"| {r} | {fmt(get(m, r))} | {fmt(get(triv, r))} | {fmt(PAPER.get(r))} |")
    lines.append(f"| n (val samples) | {m.get('n')} | {triv.get('n')} | 14375 + 4500 |")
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
