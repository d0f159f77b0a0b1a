"""`bike8d reproduce`: one command from nothing to the paper's tables and figures.

Stages, each resumable (a stage that finished leaves a marker and is skipped on a re-run; synthesis
and training resume mid-way by themselves):

    synth -> train -> evaluate -> baseline (GT 2D + noise, and the network's 2D) -> trivial -> report

`--quick` is a small synthetic set and `configs/quick.yaml` (about 20 minutes on 2 cores);
`--full` is the paper's recipe (`--preset paper`, `configs/paper.yaml`; a GPU machine and the SAM
checkpoint named in that config).
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from bike8d.errors import Bike8dError
from bike8d.evaluate import write_trivial_predictions

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Recipe:
    """What each scale renders and trains."""

    name: str
    synth_args: tuple[str, ...]  # arguments of `bike8d synth` besides --out
    config: str  # a file in configs/
    train_overrides: tuple[str, ...] = ()  # `bike8d train --set` items
    baseline_sigma: float = 2.0


RECIPES = {
    # 3,000 frames: the quick model generalises far better than on a few hundred (same samples seen).
    "quick": Recipe("quick", ("--num", "3000", "--seed", "1", "--rider-fraction", "0.3", "--size", "512"),
                    "quick.yaml", train_overrides=("train.epochs=12",)),
    "full": Recipe("full", ("--preset", "paper", "--seed", "1", "--workers", str(os.cpu_count() or 1)),
                   "paper.yaml"),
}


def config_path(name: str) -> str:
    """A config from the repository's configs/ folder (beside the package)."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", name)
    if not os.path.exists(path):
        raise Bike8dError(f"config {name!r} not found (looked in {os.path.dirname(path)})")
    return path


def _run(argv: list[str]) -> None:
    """Run one `bike8d` subcommand as its own process (the command line is the interface between the
    stages, and each stage's memory is returned when it ends); a failure raises Bike8dError."""
    log.info("bike8d %s", " ".join(argv))
    rc = subprocess.call([sys.executable, "-m", "bike8d.cli", *argv])
    if rc:
        raise Bike8dError(f"stage `bike8d {argv[0]}` failed (exit {rc}); fix it and run reproduce again "
                          "(finished stages are kept)")


class Stages:
    """Markers in WORK/.stages/<name>.done say which stages finished."""

    def __init__(self, work: str):
        self.dir = os.path.join(work, ".stages")
        os.makedirs(self.dir, exist_ok=True)

    def done(self, name: str) -> bool:
        return os.path.exists(os.path.join(self.dir, f"{name}.done"))

    def run(self, name: str, fn) -> None:
        if self.done(name):
            log.info("stage %s: done before, skipped", name)
            return
        t0 = time.time()
        fn()
        with open(os.path.join(self.dir, f"{name}.done"), "w") as f:
            json.dump({"seconds": round(time.time() - t0, 1)}, f)
        log.info("stage %s: %.0f s", name, time.time() - t0)


def preflight(config: str, overrides: list[str]) -> None:
    """Fail before hours of rendering when the training config cannot run (e.g. no SAM checkpoint)."""
    from bike8d.train import load_config

    cfg = load_config(config, overrides)
    if cfg.model.encoder == "sam_vit_b" and not os.path.isfile(cfg.model.sam_checkpoint):
        raise Bike8dError(f"{config}: model.sam_checkpoint {cfg.model.sam_checkpoint!r} does not exist; "
                          "download SAM's sam_vit_b_01ec64.pth and pass "
                          "--set model.sam_checkpoint=/path/to/sam_vit_b_01ec64.pth")


def reproduce(scale: str, work: str, overrides: list[str] = ()) -> str:
    """Run every stage of a recipe into `work`; returns the report's path.

    `overrides` are `bike8d train --set` items added to the recipe's own.
    """
    recipe = RECIPES[scale]
    train_sets = [*recipe.train_overrides, *overrides]
    preflight(config_path(recipe.config), train_sets)
    os.makedirs(work, exist_ok=True)
    data = os.path.join(work, "data")
    run_dir = os.path.join(work, "run")
    eval_dir = os.path.join(work, "evaluate")
    base = os.path.join(work, "baseline")
    stages = Stages(work)

    stages.run("synth", lambda: _run(["synth", "--out", data, *recipe.synth_args]))
    resume = ["--resume"] if os.path.isdir(run_dir) and os.listdir(run_dir) else []
    sets = [a for kv in train_sets for a in ("--set", kv)]
    stages.run("train", lambda: _run(["train", "--config", config_path(recipe.config), "--data", data,
                                      "--out", run_dir, *resume, *sets]))
    stages.run("evaluate", lambda: _run(["evaluate", "--checkpoint", run_dir, "--data", data,
                                         "--out", eval_dir]))
    stages.run("baseline", lambda: _run(["baseline", "--data", data, "--out", base, "--sigma",
                                         str(recipe.baseline_sigma), "--keypoints-from",
                                         os.path.join(eval_dir, "predictions.json")]))
    trivial = os.path.join(work, "trivial", "predictions.json")
    stages.run("trivial", lambda: write_trivial_predictions(data, trivial))
    report_dir = os.path.join(work, "report")

    def report():
        from bike8d.report import work_folder_inputs, write_report

        gt_data, methods, log_dir = work_folder_inputs(work)
        write_report(report_dir, os.path.join(gt_data, "annotations.json"), methods, log_dir=log_dir,
                     title=f"bike8d reproduce --{scale}")

    stages.run("report", report)
    return os.path.join(report_dir, "report.md")


def reproduce_from_cli(args) -> None:
    scale = "quick" if args.quick else "full"
    work = args.out or os.path.join("runs", f"reproduce-{scale}")
    path = reproduce(scale, work, args.set)
    print(f"report: {os.path.abspath(path)}")
