"""Synthetic-data generator speed as a user sees it: `bike8d synth` frames/s at 512 px, MSAA 4x, PNG
included, with one and with more rendering processes -- for this checkout and, side by side in the same
run, for another checkout of the code (e.g. the previous release).

Usage:
    git worktree add /tmp/old <commit>            # the code to compare with (optional)
    OMP_NUM_THREADS=1 python benchmarks/synth_speed.py [--frames 300] [--workers 1,2] [--baseline /tmp/old]

Each measurement is a fresh `python -m bike8d.cli synth` process; its throughput is the one it logs
("rendered N frames in T s": rendering, annotation and file writes, not the interpreter start-up).
The mix is the README's data command: all bicycles, 30 % of frames with a rider.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

RATE = re.compile(r"rendered (\d+) frames in ([\d.]+) s")


def synth_fps(code: str, frames: int, workers: int, camera: str, seed: int = 7) -> float:
    """frames/s of `bike8d synth` run from the checkout `code`."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "bike8d.cli", "synth", "--out", os.path.join(d, "ds"),
               "--num", str(frames),
               "--seed", str(seed), "--rider-fraction", "0.3", "--workers", str(workers)]
        if camera != "spec":
            cmd += ["--camera", camera]
        env = {**os.environ, "PYTHONPATH": code, "OMP_NUM_THREADS": "1"}
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=code)
        if r.returncode:
            raise SystemExit(f"{' '.join(cmd)} failed in {code}:\n{r.stderr[-2000:]}")
        m = RATE.search(r.stderr + r.stdout)
        if not m:
            raise SystemExit(f"no throughput line in the output of {' '.join(cmd)}")
        return int(m.group(1)) / float(m.group(2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--baseline", default=None, help="another checkout of bike8d to measure beside this one")
    a = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    codes = [("this checkout", here)] + ([("baseline " + a.baseline, a.baseline)] if a.baseline else [])
    print(f"machine: {os.cpu_count()} CPU cores; {a.frames} frames a run, 512 px, MSAA 4x, 30 % riders")
    print(f"{'code':42s} {'camera':7s} " + " ".join(f"{'workers ' + w:>10s}" for w in a.workers.split(",")))
    for name, code in codes:
        cameras = ("spec", "random") if code == here else ("spec",)
        for camera in cameras:
            rates = [synth_fps(code, a.frames, int(w), camera) for w in a.workers.split(",")]
            print(f"{name[:42]:42s} {camera:7s} " + " ".join(f"{r:8.1f}/s" for r in rates), flush=True)


if __name__ == "__main__":
    main()
