#!/usr/bin/env python3
"""Ship a trained run as the package's default model: weights only, with its provenance beside it.

    python scripts/ship_model.py RUN --data-command "bike8d synth ..." --train-command "bike8d train ..." \
        --commit SHA [--real-benchmark metrics.json] [--set model.fit_KEY=VALUE ...]
    python scripts/ship_model.py --reship --set model.fit_KEY=VALUE ... --metrics EVAL/metrics.json \
        --real-benchmark metrics.json --why "..."

Writes bike8d/weights/default.safetensors (the run's best checkpoint without optimizer state or RNG, so
it is small and rebuilds its network from its own config) and bike8d/weights/default.json: the commands
that made it, the commit they ran at, the training time and samples, and the validation metrics.
`--set model.fit_*=V` changes the shipped config's test-time fit (not the weights). `--reship` applies
such a change to the model already shipped: same weights and training provenance, the change recorded
under "inference_changes" with its reason, the validation (`bike8d evaluate` metrics.json, measured
with the change) and real-photo numbers replaced.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path

from bike8d.atomic import write_json_atomic
from bike8d.evaluate import inference_overrides
from bike8d.model.checkpoint import default_weights, load_model, model_config, resolve, save_checkpoint
from bike8d.model.config import to_dict

VALIDATION_KEYS = ("n", "mae", "mae_sym", "add", "ar3d", "recall")


def shipped_config(meta: dict, items: list[str]) -> dict:
    """The checkpoint's run config with --set model.fit_* changes applied."""
    config = dict(meta["config"])
    if items:
        config["model"] = to_dict(inference_overrides(model_config(meta), items))
    return config


def write(model, meta: dict, config: dict, prov: dict) -> None:
    """`model` (with its checkpoint's metadata) as the default weights, under `config`, and `prov`."""
    dest = default_weights()
    save_checkpoint(dest, model, config, state=meta.get("state"))
    prov.update(weights=dest.name, bytes=os.path.getsize(dest), config=config)
    write_json_atomic(dest.with_suffix(".json"), prov, indent=1)
    print(f"wrote {dest} ({prov['bytes'] / 1e6:.1f} MB) and {dest.with_suffix('.json')}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", help="a `bike8d train --out` folder")
    ap.add_argument("--data-command")
    ap.add_argument("--train-command")
    ap.add_argument("--commit", help="the commit the training ran at")
    ap.add_argument("--real-benchmark", default=None, help="benchmarks/real_photos.py metrics.json to record")
    ap.add_argument("--set", action="append", default=[], metavar="model.fit_KEY=VALUE",
                    help="change the shipped config's test-time fit (repeatable)")
    ap.add_argument("--reship", action="store_true", help="apply --set to the model already shipped")
    ap.add_argument("--metrics", help="with --reship: `bike8d evaluate` metrics.json measured with it")
    ap.add_argument("--why", help="with --reship: the reason, recorded beside the change")
    ap.add_argument("--backgrounds", default="procedural",
                    help="with --reship: the `bike8d evaluate --backgrounds` of --metrics")
    args = ap.parse_args()
    today = datetime.date.today().isoformat()
    if args.reship:
        if args.run or not (args.set and args.metrics and args.real_benchmark and args.why):
            ap.error("--reship takes no RUN and needs --set, --metrics, --real-benchmark and --why")
        ckpt = default_weights()
        model, meta = load_model(ckpt)
        prov = json.loads(ckpt.with_suffix(".json").read_text())
        metrics = json.loads(Path(args.metrics).read_text())
        prov["inference_changes"] = [*prov.get("inference_changes", []),
                                     {"made": today, "set": args.set, "why": args.why}]
        prov["validation"] = {"split": "val of the data above", "backgrounds": args.backgrounds,
                              **{k: metrics.get(k) for k in VALIDATION_KEYS}}
        prov["real_photos"] = json.loads(Path(args.real_benchmark).read_text())
        write(model, meta, shipped_config(meta, args.set), prov)
        return
    if not (args.run and args.data_command and args.train_command and args.commit):
        ap.error("RUN, --data-command, --train-command and --commit are required")
    run = Path(args.run)
    model, meta = load_model(resolve(run))
    metrics = json.loads((run / "metrics.json").read_text())
    summary = json.loads((run / "train_summary.json").read_text())
    prov = {
        "made": today,
        "commit": args.commit,
        "data_command": args.data_command,
        "train_command": args.train_command,
        "training": {k: summary[k] for k in ("steps", "epochs", "train_seconds", "samples")},
        "validation": {"split": "val of the data above", **{k: metrics.get(k) for k in VALIDATION_KEYS}},
    }
    if args.set:
        prov["inference_changes"] = [{"made": today, "set": args.set, "why": "set when shipped"}]
    if args.real_benchmark:
        prov["real_photos"] = json.loads(Path(args.real_benchmark).read_text())
    write(model, meta, shipped_config(meta, args.set), prov)


if __name__ == "__main__":
    main()
