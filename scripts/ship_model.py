#!/usr/bin/env python3
"""Ship a trained run as the package's default model: weights only, with its provenance beside it.

    python scripts/ship_model.py RUN --data-command "bike8d synth ..." --train-command "bike8d train ..." \
        [--commit SHA] [--real-benchmark metrics.json]

Writes bike8d/weights/default.safetensors (the run's best checkpoint without optimizer state or RNG, so
it is small and rebuilds its network from its own config) and bike8d/weights/default.json: the commands
that made it, the commit they ran at, the training time and samples, and the validation metrics.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path

from bike8d.atomic import write_json_atomic
from bike8d.model.checkpoint import default_weights, load_model, read_checkpoint, resolve, save_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a `bike8d train --out` folder")
    ap.add_argument("--data-command", required=True)
    ap.add_argument("--train-command", required=True)
    ap.add_argument("--commit", required=True, help="the commit the training ran at")
    ap.add_argument("--real-benchmark", default=None, help="benchmarks/real_photos.py metrics.json to record")
    args = ap.parse_args()
    run = Path(args.run)
    ckpt = resolve(run)
    model, meta = load_model(ckpt)
    _, full = read_checkpoint(ckpt)
    dest = default_weights()
    save_checkpoint(dest, model, meta["config"], state=full.get("state"))
    metrics = json.loads((run / "metrics.json").read_text())
    summary = json.loads((run / "train_summary.json").read_text())
    prov = {
        "weights": dest.name,
        "bytes": os.path.getsize(dest),
        "made": datetime.date.today().isoformat(),
        "commit": args.commit,
        "data_command": args.data_command,
        "train_command": args.train_command,
        "config": meta["config"],
        "training": {k: summary[k] for k in ("steps", "epochs", "train_seconds", "samples")},
        "validation": {
            "split": "val of the data above",
            "n": metrics.get("n"),
            "mae": metrics.get("mae"),
            "mae_sym": metrics.get("mae_sym"),
            "add": metrics.get("add"),
            "ar3d": metrics.get("ar3d"),
            "recall": metrics.get("recall"),
        },
    }
    if args.real_benchmark:
        prov["real_photos"] = json.loads(Path(args.real_benchmark).read_text())
    write_json_atomic(dest.with_suffix(".json"), prov, indent=1)
    print(f"wrote {dest} ({prov['bytes'] / 1e6:.1f} MB) and {dest.with_suffix('.json')}")


if __name__ == "__main__":
    main()
