"""Synthetic-data generator speed: frames/s per process at 512 px (with and without riders), the
anti-aliasing cost, and the scaling of `bike8d synth --workers` on this machine.

Usage: OMP_NUM_THREADS=1 python benchmarks/synth_speed.py [--frames 40] [--size 512] [--workers 1,2]
Prints one line per measurement and the estimated time of the paper-scale set (76,400 frames).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from bike8d.data import synth
from bike8d.data.synth import PAPER_TOTAL, SynthConfig
from bike8d.geometry.camera import Camera
from bike8d.render.scene import SceneRenderer

BIKES = ("road-1", "city-1", "mountain-1", "kids-1")


def per_process(size: int, frames: int, rider_fraction: float, samples: int) -> tuple[float, float]:
    """(frames/s rendering + annotating, frames/s including the PNG write), bicycles pre-built."""
    content = SynthConfig(out="-", num=frames, seed=0, rider_fraction=rider_fraction, bikes=BIKES,
                          size=size, samples=samples).content()
    scene = SceneRenderer(Camera.default(size), samples=samples)
    for i in range(8):  # warm-up: build and upload the bicycles and riders once
        synth.render_frame(scene, content, i)
    t = time.perf_counter()
    for i in range(frames):
        synth.render_frame(scene, content, 1000 + i)
    render_fps = frames / (time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as d:
        os.makedirs(os.path.join(d, "images"))
        os.makedirs(os.path.join(d, "frames"))
        t = time.perf_counter()
        for i in range(frames):
            synth.write_frame(scene, d, content, 1000 + i)
        write_fps = frames / (time.perf_counter() - t)
    scene.release()
    return render_fps, write_fps


def with_workers(size: int, frames: int, workers: int) -> float:
    """Wall-clock frames/s of a fresh `bike8d synth` process (start-up and bicycle builds included)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "bike8d.cli", "synth", "--out", os.path.join(d, "ds"),
               "--num", str(frames),
               "--rider-fraction", "0.25", "--bikes", ",".join(BIKES), "--size", str(size),
               "--workers", str(workers)]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return frames / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--workers", default="1,2")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPU cores; {a.size} px; bicycles {', '.join(BIKES)}")
    fps = {}
    for label, rf, samples in (("no rider, MSAA 4x", 0.0, 4), ("rider, MSAA 4x", 1.0, 4),
                               ("no rider, MSAA 2x", 0.0, 2), ("no rider, no AA", 0.0, 0)):
        r, w = per_process(a.size, a.frames, rf, samples)
        fps[label] = w
        print(f"per process, {label:18s}: {r:6.1f} frames/s rendered+annotated, {w:6.1f} frames/s with PNG")
    n = 5 * a.frames
    for k in (int(x) for x in a.workers.split(",")):
        f = with_workers(a.size, n, k)
        print(f"bike8d synth --workers {k}: {f:6.1f} frames/s wall clock over {n} frames (25% riders, "
              f"process start and bicycle builds included)")
    cyclists = 14400 + 4500
    hours = ((PAPER_TOTAL - cyclists) / fps["no rider, MSAA 4x"] + cyclists / fps["rider, MSAA 4x"]) / 3600
    print(f"paper preset ({PAPER_TOTAL} frames, {cyclists} with riders): ~{hours:.2f} h in one process")


if __name__ == "__main__":
    main()
