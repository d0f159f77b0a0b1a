#!/usr/bin/env python3
"""Ship a trained model in the package: weights only, with its provenance beside it.

    python scripts/ship_model.py RUN --data-command "bike8d synth ..." --train-command "bike8d train ..." \
        --commit SHA [--name NAME] [--half] [--real-benchmark metrics.json] [--set model.fit_KEY=VALUE ...]
    python scripts/ship_model.py CKPT --metrics EVAL/metrics.json [--metrics-random EVAL/metrics.json \
        --random-data-command "bike8d synth ..."] ...
    python scripts/ship_model.py --reship [--name NAME] --set model.fit_KEY=VALUE ... \
        --metrics EVAL/metrics.json --real-benchmark metrics.json --why "..."

Writes bike8d/weights/NAME.safetensors (NAME "default" unless given: the model `bike8d predict` uses
without --model; another name is chosen with `--model NAME`) and NAME.json beside it. The weights file is
the run's best checkpoint (or the checkpoint file CKPT, e.g. a blend of two runs) without optimizer state
or RNG, so it is small and rebuilds its network from its own config; `--half` stores its weights in
float16 (half the bytes; read back as float32). NAME.json holds the commands that made it, the commit
they ran at, the training time and samples (a run folder's), and the validation metrics (the run's own,
or `--metrics`: a `bike8d evaluate` metrics.json; `--metrics-random` one on random cameras).
`--set model.fit_*=V` changes the shipped config's test-time fit (not the weights); `--isnet-model PATH`
names a frozen ONNX encoder (model.encoder isnet or conv+isnet) where its users will have it, `~` allowed,
as the file is never shipped. `--reship` applies
such a change to a model already shipped: same weights and training provenance, the change recorded
under "inference_changes" with its reason, the validation (`bike8d evaluate` metrics.json, measured
with the change) and real-photo numbers replaced.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path

import torch

from bike8d.atomic import write_json_atomic
from bike8d.evaluate import inference_overrides
from bike8d.model.checkpoint import load_model, model_config, save_checkpoint, shipped_weights
from bike8d.model.config import to_dict

VALIDATION_KEYS = ("n", "mae", "mae_sym", "add", "ar3d", "recall")


def shipped_config(meta: dict, items: list[str], isnet_model: str | None = None) -> dict:
    """The checkpoint's run config with --set model.fit_* changes applied, and with --isnet-model the
    frozen encoder's file named where its users will have it (the run's names the trainer's machine)."""
    config = dict(meta["config"])
    if items:
        config["model"] = to_dict(inference_overrides(model_config(meta), items))
    if isnet_model is not None:
        if config["model"].get("encoder") not in ("isnet", "conv+isnet"):
            raise SystemExit(f"--isnet-model: the model's encoder is {config['model'].get('encoder')!r}, "
                             "not isnet or conv+isnet")
        config["model"] = {**config["model"], "isnet_model": isnet_model}
    return config


def validation(metrics_file: str | os.PathLike, **extra) -> dict:
    """The numbers of a `bike8d evaluate` (or training) metrics.json that the provenance records."""
    metrics = json.loads(Path(metrics_file).read_text())
    return {"split": "val of the data above", **extra, **{k: metrics.get(k) for k in VALIDATION_KEYS}}


def random_validation(metrics_file: str | os.PathLike, data_command: str | None, backgrounds: str) -> dict:
    """validation() of a random-camera set, evaluated whole (--split all), and the command that made it."""
    return validation(metrics_file, split="all", data_command=data_command, backgrounds=backgrounds)


def write(name: str, model, meta: dict, config: dict, prov: dict, half: bool = False) -> None:
    """`model` (with its checkpoint's metadata) as the shipped model `name`, under `config`, and `prov`."""
    dest = shipped_weights(name)
    save_checkpoint(dest, model, config, state=meta.get("state"), dtype=torch.float16 if half else None)
    prov.update(weights=dest.name, bytes=os.path.getsize(dest),
                weights_dtype="float16" if half else "float32", config=config)
    write_json_atomic(dest.with_suffix(".json"), prov, indent=1)
    print(f"wrote {dest} ({prov['bytes'] / 1e6:.1f} MB) and {dest.with_suffix('.json')}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?",
                    help="a `bike8d train --out` folder, or a checkpoint file (with --metrics)")
    ap.add_argument("--name", default="default", help="the shipped model's name (default: default)")
    ap.add_argument("--half", action="store_true", help="store the weights in float16")
    ap.add_argument("--data-command")
    ap.add_argument("--train-command")
    ap.add_argument("--commit", help="the commit the training ran at")
    ap.add_argument("--real-benchmark", default=None, help="benchmarks/real_photos.py metrics.json to record")
    ap.add_argument("--set", action="append", default=[], metavar="model.fit_KEY=VALUE",
                    help="change the shipped config's test-time fit (repeatable)")
    ap.add_argument("--reship", action="store_true", help="apply --set to the model already shipped")
    ap.add_argument("--isnet-model", default=None, metavar="PATH",
                    help="a frozen ONNX encoder's file as its users will have it, e.g. "
                    "~/.cache/bike8d/detector/centernet-features.onnx (model.isnet_model)")
    ap.add_argument("--metrics", help="`bike8d evaluate` metrics.json of the model as shipped (paper camera; "
                    "with --reship measured with the change); a run folder's own by default")
    ap.add_argument("--metrics-random", help="`bike8d evaluate` metrics.json on random cameras, to record")
    ap.add_argument("--random-data-command", help="the `bike8d synth` command of --metrics-random's set")
    ap.add_argument("--why", help="with --reship: the reason, recorded beside the change")
    ap.add_argument("--backgrounds", default="procedural",
                    help="with --reship: the `bike8d evaluate --backgrounds` of --metrics")
    args = ap.parse_args()
    today = datetime.date.today().isoformat()
    if args.reship:
        if args.run or not (args.set and args.metrics and args.real_benchmark and args.why):
            ap.error("--reship takes no RUN and needs --set, --metrics, --real-benchmark and --why")
        ckpt = shipped_weights(args.name)
        model, meta = load_model(ckpt)
        prov = json.loads(ckpt.with_suffix(".json").read_text())
        prov["inference_changes"] = [*prov.get("inference_changes", []),
                                     {"made": today, "set": args.set, "why": args.why}]
        prov["validation"] = validation(args.metrics, backgrounds=args.backgrounds)
        if args.metrics_random:
            before = prov.get("validation_random_cameras", {}).get("data_command")
            prov["validation_random_cameras"] = random_validation(
                args.metrics_random, args.random_data_command or before, args.backgrounds)
        prov["real_photos"] = json.loads(Path(args.real_benchmark).read_text())
        half = prov.get("weights_dtype") == "float16"  # stored as it was
        write(args.name, model, meta, shipped_config(meta, args.set), prov, half)
        return
    if not (args.run and args.data_command and args.train_command and args.commit):
        ap.error("RUN, --data-command, --train-command and --commit are required")
    run = Path(args.run)
    if not run.is_dir() and not args.metrics:
        ap.error(f"{run} is a checkpoint file, not a run folder: give its --metrics (bike8d evaluate)")
    model, meta = load_model(run)
    prov = {"made": today, "commit": args.commit, "data_command": args.data_command,
            "train_command": args.train_command}
    if run.is_dir():
        summary = json.loads((run / "train_summary.json").read_text())
        prov["training"] = {k: summary[k] for k in ("steps", "epochs", "train_seconds", "samples")}
    prov["validation"] = validation(args.metrics or run / "metrics.json",
                                    **({"backgrounds": args.backgrounds} if args.metrics else {}))
    if args.metrics_random:
        prov["validation_random_cameras"] = random_validation(args.metrics_random, args.random_data_command,
                                                              args.backgrounds)
    if args.set:
        prov["inference_changes"] = [{"made": today, "set": args.set, "why": "set when shipped"}]
    if args.real_benchmark:
        prov["real_photos"] = json.loads(Path(args.real_benchmark).read_text())
    write(args.name, model, meta, shipped_config(meta, args.set, args.isnet_model), prov, args.half)


if __name__ == "__main__":
    main()
