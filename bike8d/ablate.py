"""`bike8d ablate`: train and evaluate the paper's ablation rows (Table 4) from one config.

Rows (`bike8d.losses.ABLATIONS`): the full 8D model; without L_ps; without L_ps and L_3D; without
L_2DK and L_2Dcon; the 6D mode (L_R and L_T alone). Each row trains into OUT/<row>/ with the same
data, seed and schedule; a finished row (its metrics.json exists) is skipped, an interrupted one resumes.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os

from bike8d.atomic import write_json_atomic, write_text_atomic
from bike8d.losses import ABLATIONS

log = logging.getLogger(__name__)


def ablate(config: str, data: str, out: str, rows: tuple[str, ...] = tuple(ABLATIONS),
           overrides: list[str] = ()) -> str:
    """Train every row, write OUT/ablation.md (Table 4 layout) and OUT/ablation.json; returns the .md path."""
    from bike8d.report import table_ablation
    from bike8d.train import load_config, train

    base = load_config(config, overrides)
    results: dict[str, dict] = {}
    for row in rows:
        run = os.path.join(out, row)
        metrics_path = os.path.join(run, "metrics.json")
        if os.path.exists(metrics_path):
            log.info("ablation %s: finished before, reading %s", row, metrics_path)
        else:
            loss = dataclasses.replace(base.loss, disabled=list(ABLATIONS[row]))
            cfg = dataclasses.replace(base, loss=loss)
            resume = os.path.exists(os.path.join(run, "last.safetensors"))
            log.info("ablation %s: training with loss.disabled=%s%s", row, list(ABLATIONS[row]),
                     " (resuming)" if resume else "")
            train(cfg, data, run, resume=resume)
        with open(metrics_path) as f:
            results[row] = json.load(f)
    os.makedirs(out, exist_ok=True)
    md = ["# Ablations (Table 4 layout)", "",
          f"Config `{config}`, data `{data}`, validation split. Rows marked *paper* are the paper's numbers "
          "on its own data.", "", table_ablation(list(results.items())), ""]
    path = os.path.join(out, "ablation.md")
    write_text_atomic(path, "\n".join(md))
    write_json_atomic(os.path.join(out, "ablation.json"), results, indent=1)
    return path


def ablate_from_cli(args) -> None:
    rows = tuple(args.rows.split(",")) if args.rows else tuple(ABLATIONS)
    print(f"wrote {ablate(args.config, args.data, args.out, rows, args.set)}")
