"""Each sim-to-real lever on its own: short fine-tunes of the shipped model, scored on renders and photos.

    python benchmarks/photo_ablation.py --data DATA --dev DEV --backgrounds BG --out OUT \
        [--looks-data LOOKS] [--segmenter isnet-small.onnx] [--steps 300] [--rows control,boxes,...]
        [--init CKPT] [--table-only]

DATA: `bike8d synth --out DATA --num 10000 --seed 11 --rider-fraction 0.3` (the shipped model's set, so
its validation split is the one the model was selected on); DEV: `python scripts/real_dev.py --out DEV`;
BG: `python scripts/backgrounds.py --out BG`; LOOKS (row `appearance`): DATA's frames rendered with
random appearance (`bike8d synth --out LOOKS --num 5000 --seed 11 --rider-fraction 0.3 --appearance
random`: the poses, cameras and splits of DATA's first 5,000 frames). Every row fine-tunes
`configs/photo.yaml`'s network from the shipped model (or --init) for --steps steps at a constant lr 1e-4
with every lever off but its own (`control`: none, to separate the lever from the extra steps), then runs
`bike8d evaluate` on DATA's validation split (procedural backgrounds for every row) and
`benchmarks/real_photos.py` on DEV's held-out part (rows `control` and `mask` also with the segmenter).
Row `appearance` trains on LOOKS and is scored on DATA like the others. Rows already done (OUT/ROW/done)
are skipped: the job is resumable. Prints the markdown table (synthetic MAE and ADD, real-photo facing,
front/rear, median heading, PCK@0.1, both box kinds, training seconds) and writes OUT/table.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from bike8d.atomic import write_json_atomic
from bike8d.kinematics.pose import PARAMS

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
COMMON = ["train.epochs=1", "train.lr_schedule=constant", "train.lr=1e-4", "train.warmup_steps=20",
          "train.progress=false", "train.checkpoint_every=1000"]
OFF = ["train.box_kind=cyclist", "train.box_noise=0", "train.augment_p=0.25", "train.augment_degrees=30",
       "train.colour=0", "train.photo=0", "train.clutter=0", "train.mask_grey=0"]
ROWS = {  # row -> (its --set overrides, uses --real, uses --backgrounds); "appearance" trains on --looks-data
    "control": ([], False, False),
    "boxes": (["train.box_kind=either", "train.box_noise=1"], False, False),
    "bg": ([], False, True),
    "colour": (["train.augment_p=0.5", "train.augment_degrees=180", "train.colour=0.5"], False, False),
    "photo": (["train.photo=0.7"], False, False),
    "clutter": (["train.clutter=0.3"], False, False),
    "mask": (["train.mask_grey=0.5"], False, False),
    "real": ([], True, False),
    "appearance": ([], False, False),
}
WITH_SEGMENTER = ("control", "mask")


def run(cmd: list[str], log: Path) -> None:
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode:
        sys.exit(f"{' '.join(cmd[:4])} ... failed (exit {r.returncode}): see {log}")


def do_row(name: str, args) -> None:
    out = Path(args.out) / name
    if (out / "done").is_file():
        return
    shutil.rmtree(out / "run", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    sets, real, bg = ROWS[name]
    overrides = COMMON + [f"train.max_steps={args.steps}"] + OFF + sets
    if bg:
        overrides.append(f"train.backgrounds={args.backgrounds}")
    if args.init:
        overrides.append(f"train.init={args.init}")
    train_data = args.looks_data if name == "appearance" else args.data
    if train_data is None:
        sys.exit("row appearance needs --looks-data (DATA rendered with --appearance random)")
    cmd = [sys.executable, "-m", "bike8d.cli", "train", "--config", str(ROOT / "configs" / "photo.yaml"),
           "--data", train_data, "--out", str(out / "run")] + [a for o in overrides for a in ("--set", o)]
    if real:
        cmd += ["--real", args.dev]
    t0 = time.perf_counter()
    run(cmd, out / "train.log")
    seconds = time.perf_counter() - t0
    ckpt = str(out / "run" / "last.safetensors")
    run([sys.executable, "-m", "bike8d.cli", "evaluate", "--checkpoint", ckpt, "--data", args.data,
         "--backgrounds", "procedural", "--out", str(out / "syn")], out / "eval.log")  # every row alike
    bench = [sys.executable, str(HERE / "real_photos.py"), "--data", args.dev, "--model", ckpt]
    run(bench + ["--out", str(out / "real")], out / "real.log")
    if args.segmenter and name in WITH_SEGMENTER:
        run(bench + ["--segmenter", args.segmenter, "--masks", str(Path(args.out) / "masks"),
                     "--out", str(out / "real_seg")], out / "real_seg.log")
    write_json_atomic(out / "done", {"train_seconds": seconds, "steps": args.steps})


def cells(label: str, syn: dict, real: dict, seconds: float | None) -> str:
    mae = syn["mae"]
    parts = [label] + [f"{mae[p]:.1f}" if p.startswith("theta") else f"{mae[p]:.3f}" for p in PARAMS]
    parts.append(f"{syn['add']:.3f}")
    for kind in ("cyclist", "bicycle"):
        m = real[kind]
        parts += [f"{m['facing_side_correct'][0]}/{m['facing_side_correct'][1]}",
                  f"{m['front_rear_correct'][0]}/{m['front_rear_correct'][1]}",
                  f"{m['heading_error_median']:.0f}°", f"{100 * m['pck0.1_pose']:.0f} %"]
    parts.append("—" if seconds is None else f"{seconds / 60:.1f}")
    return "| " + " | ".join(parts) + " |"


def table(args) -> str:
    head = (["row"] + list(PARAMS) + ["ADD"]
            + [f"{k} {c}" for k in ("cyc.", "bic.") for c in ("facing", "front/rear", "heading", "PCK@0.1")]
            + ["train min"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if args.baseline:  # the shipped model itself: SYN_METRICS,REAL_DIR
        syn, real = args.baseline.split(",")
        real_m = json.load(open(Path(real) / "metrics.json"))
        lines.append(cells("baseline", json.load(open(syn)), real_m, None))
    for name in args.rows:
        out = Path(args.out) / name
        if not (out / "done").is_file():
            continue
        done = json.load(open(out / "done"))
        syn = json.load(open(out / "syn" / "metrics.json"))
        for sub, label in (("real", name), ("real_seg", f"{name} + segmenter")):
            if (out / sub / "metrics.json").is_file():
                real = json.load(open(out / sub / "metrics.json"))
                lines.append(cells(label, syn, real, done["train_seconds"] if sub == "real" else None))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--dev", required=True)
    ap.add_argument("--backgrounds", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--segmenter", default=None)
    ap.add_argument("--looks-data", default=None,
                    help="row appearance: DATA rendered with --appearance random")
    ap.add_argument("--init", default=None,
                    help="the model every row starts from (default: configs/photo.yaml's train.init)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rows", default=",".join(ROWS), type=lambda s: s.split(","))
    ap.add_argument("--baseline", default=None, metavar="SYN_METRICS,REAL_DIR",
                    help="a first row: the shipped model's evaluate metrics.json, real_photos output")
    ap.add_argument("--table-only", action="store_true", help="print the table of the rows done")
    args = ap.parse_args()
    unknown = [r for r in args.rows if r not in ROWS]
    if unknown:
        sys.exit(f"--rows: unknown {unknown} (known: {', '.join(ROWS)})")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if not args.table_only:
        for name in args.rows:
            do_row(name, args)
    text = table(args)
    (Path(args.out) / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
