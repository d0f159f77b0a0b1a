"""Training throughput (samples/s) of a config's network on random tensors (no data loading).

OMP_NUM_THREADS=2 python benchmarks/train_speed.py --config configs/cpu.yaml [--steps 10] [--set k=v]
"""

from __future__ import annotations

import argparse
import time

import torch

from bike8d.geometry.camera import DEFAULT_C, DEFAULT_K
from bike8d.kinematics.keypoints import NUM_KEYPOINTS
from bike8d.losses import compute_losses, total_loss
from bike8d.model.network import build_network, count_parameters
from bike8d.train import load_config


def fake_batch(b: int, crop: int, image: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        "crop": torch.randint(0, 256, (b, 3, crop, crop), dtype=torch.uint8, generator=g),
        "image": torch.randint(0, 256, (b, 3, image, image), dtype=torch.uint8, generator=g),
        "box_info": torch.rand(b, 4, generator=g),
        "box": torch.tensor([[180.0, 200, 150, 120]]).expand(b, 4),
        "kp2d": torch.rand(b, NUM_KEYPOINTS, 2, generator=g) * 2 - 1,
        "vis": torch.full((b, NUM_KEYPOINTS), 2.0),
        "K": torch.tensor(DEFAULT_K, dtype=torch.float32).expand(b, 3, 3),
        "C": torch.tensor(DEFAULT_C, dtype=torch.float32).expand(b, 3),
        "pose": torch.zeros(b, 8),
        "canonical": torch.zeros(b, NUM_KEYPOINTS, 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/cpu.yaml")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    torch.manual_seed(0)
    net = build_network(cfg.model)
    mf = torch.channels_last if cfg.train.channels_last else torch.contiguous_format
    net = net.to(memory_format=mf).train()
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=cfg.train.lr)
    b = cfg.train.batch_size
    batch = fake_batch(b, cfg.model.crop_size, cfg.model.image_size)
    batch["crop"] = batch["crop"].contiguous(memory_format=mf)
    batch["image"] = batch["image"].contiguous(memory_format=mf)
    times = []
    for i in range(args.steps + 2):
        t = time.perf_counter()
        out = net(batch["crop"], batch["image"], batch["box_info"])
        loss = total_loss(
            compute_losses(out, batch, cfg.loss, net.kappa_mu, cfg.model.delta_scale_m), cfg.loss
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t)
    s = sorted(times)[len(times) // 2]
    print(
        f"{args.config}: {count_parameters(net) / 1e6:.2f} M trainable parameters, batch {b}, "
        f"crop {cfg.model.crop_size}, image {cfg.model.image_size}, threads {torch.get_num_threads()}: "
        f"{s * 1000:.0f} ms/step (median), {b / s:.1f} training samples/s (network only, no data loading)"
    )


if __name__ == "__main__":
    main()
