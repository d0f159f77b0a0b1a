#!/usr/bin/env python3
"""Blend two trainings of one network in weight space: (1 - w) * A + w * B.

    python scripts/blend_models.py A B --weight 0.75 --out BLEND.safetensors

A and B are checkpoints or run folders of the same network, typically a model and its fine-tuned
descendant (the renders-only model and the photo fine-tune: docs/results.md, "Twice the labelled
photos, real batches more often, and blends in weight space"). Their test-time fits (model.fit_*) may
differ: B's is kept. The blend is a checkpoint like any other: `bike8d evaluate --checkpoint`,
`bike8d predict --checkpoint`, `benchmarks/real_photos.py --model`.
"""

from __future__ import annotations

import argparse

from bike8d.model.checkpoint import blend_checkpoints


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", help="checkpoint or run folder: weight 0")
    ap.add_argument("b", help="checkpoint or run folder: weight 1 (its config is kept)")
    ap.add_argument("--weight", type=float, required=True, help="share of B, in [0, 1]")
    ap.add_argument("--out", required=True, help="the blended checkpoint (.safetensors)")
    args = ap.parse_args()
    blend_checkpoints(args.a, args.b, args.weight, args.out)
    print(f"wrote {args.out}: {1 - args.weight:g} x {args.a} + {args.weight:g} x {args.b}")


if __name__ == "__main__":
    main()
