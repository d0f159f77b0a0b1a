"""Inference speed (ms/frame, batch 1) of a config's (or checkpoint's) network: torch eager and ONNX Runtime.

    OMP_NUM_THREADS=2 python benchmarks/infer_speed.py --config configs/cpu.yaml \
        [--checkpoint RUN] [--frames 30]

Network only (crop, resize and decoding excluded); the Predictor adds ~2 ms of numpy per frame.
The test-time fit (model.fit_articulation / fit_pose, kinematics.fit) is timed on its own: it runs
after the network, in torch, and is not part of the ONNX graph.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time

import numpy as np
import torch

from bike8d.geometry.camera import Camera
from bike8d.model.checkpoint import load_model
from bike8d.model.network import build_network
from bike8d.train import load_config

OUTPUTS = ("pose", "keypoints_3d", "kp2d", "heading")


class Export(torch.nn.Module):
    """Tuple-out wrapper for ONNX."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, crop, image, box_info):
        out = self.net(crop, image, box_info)
        return tuple(out[k] for k in OUTPUTS)


def timed(fn, frames: int) -> float:
    for _ in range(3):
        fn()
    t = []
    for _ in range(frames):
        s = time.perf_counter()
        fn()
        t.append(time.perf_counter() - s)
    return 1000 * float(np.median(t))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/cpu.yaml")
    ap.add_argument("--checkpoint", default=None, help="checkpoint or run folder (default: random weights)")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--no-onnx", action="store_true")
    args = ap.parse_args()
    if args.checkpoint:
        net, _ = load_model(args.checkpoint)
        mc = net.cfg
    else:
        mc = load_config(args.config).model
        torch.manual_seed(0)
        net = build_network(mc)
    net = net.eval()
    g = torch.Generator().manual_seed(0)
    crop = torch.rand(1, 3, mc.crop_size, mc.crop_size, generator=g)
    image = torch.rand(1, 3, mc.image_size, mc.image_size, generator=g)
    box = torch.tensor([[0.1, 0.2, 0.4, 1.2]])
    threads = torch.get_num_threads()
    with torch.inference_mode():
        ms = timed(lambda: net(crop, image, box), args.frames)
        net_cl = net.to(memory_format=torch.channels_last)
        c2, i2 = (
            crop.contiguous(memory_format=torch.channels_last),
            image.contiguous(memory_format=torch.channels_last),
        )
        ms_cl = timed(lambda: net_cl(c2, i2, box), args.frames)
    print(
        f"torch eager ({threads} threads): {ms:.1f} ms/frame, channels_last {ms_cl:.1f} ms/frame "
        f"(crop {mc.crop_size}, image {mc.image_size}, encoder {mc.encoder})"
    )
    fit_cfg = dict(fit_articulation=list(mc.fit_articulation) or ["theta_p", "theta_s"], fit_pose=True)
    net.cfg = dataclasses.replace(mc, **fit_cfg)
    cam = Camera.default()
    K = torch.tensor(cam.K, dtype=torch.float32)[None]
    C = torch.tensor(np.asarray(cam.C), dtype=torch.float32)[None]
    bbox = torch.tensor([[200.0, 200.0, 150.0, 120.0]])
    with torch.inference_mode():
        out = net(crop, image, box)
        ms_fit = timed(lambda: net.fit(out, K, C, bbox), args.frames)
        net.cfg = dataclasses.replace(mc, fit_articulation=fit_cfg["fit_articulation"], fit_pose=False)
        ms_art = timed(lambda: net.fit(out, K, C, bbox), args.frames)
    net.cfg = mc
    print(
        f"test-time fit: {ms_art:.1f} ms/frame articulation grid, "
        f"{ms_fit:.1f} ms/frame with the 8D refinement"
    )
    if args.no_onnx:
        return
    try:
        import onnxruntime as ort
    except ImportError:
        print("onnxruntime not installed: skipped")
        return
    net = net.to(memory_format=torch.contiguous_format)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bike8d.onnx")
        try:
            torch.onnx.export(
                Export(net),
                (crop, image, box),
                path,
                input_names=["crop", "image", "box_info"],
                output_names=list(OUTPUTS),
                dynamo=True,
                verbose=False,
            )
        except Exception as e:  # noqa: BLE001 - report and go on
            print(f"ONNX export failed: {type(e).__name__}: {str(e)[:200]}")
            return
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        feed = {"crop": crop.numpy(), "image": image.numpy(), "box_info": box.numpy()}
        ref = Export(net)(crop, image, box)
        got = sess.run(None, feed)
        err = max(float(np.abs(a.detach().numpy() - b).max()) for a, b in zip(ref, got))
        ms_ort = timed(lambda: sess.run(None, feed), args.frames)
    print(f"ONNX Runtime ({threads} threads): {ms_ort:.1f} ms/frame (max abs difference to torch {err:.2e})")


if __name__ == "__main__":
    main()
