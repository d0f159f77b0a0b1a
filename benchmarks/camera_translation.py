"""Translation errors through random cameras, in the world and along / across the viewing ray.

    python benchmarks/camera_translation.py --paper EVAL_DIR --random RANDVAL EVAL_DIR

EVAL_DIR: a `bike8d evaluate` output on a set (its metrics.json: world MAE and `translation_ray`); the
first on the paper-camera set, the second on RANDVAL, the random-camera set (docs/results.md, "Any
camera"). Prints, for both, the world MAE of t_x, t_y, t_z, the mean error along the viewing ray
(range, also relative to the distance) and across it, and a **paper-equivalent** row: the world MAEs
on RANDVAL of a model exactly as good, relative to the distance, as this one is on the paper camera
(each random-camera sample given the paper set's mean relative range and cross-range errors, random
sign and direction, 50 draws each). Off the optical axis a range error moves the point sideways and
up or down in the world, so even that model's world t_x and t_y errors on random cameras are several
times its paper-camera ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bike8d.data.coco import load_dataset
from bike8d.kinematics.pose import TRANSLATION

DRAWS = 50


def truth(data: str) -> tuple[np.ndarray, np.ndarray]:
    """(T_gt (N, 3), camera centres C (N, 3)) of every sample of a set."""
    samples = load_dataset(data, require_3d=True).samples
    return (np.array([np.asarray(s.pose8d)[list(TRANSLATION)] for s in samples], float),
            np.array([s.C for s in samples], float))


def summary(eval_dir: str) -> dict:
    """World MAE and the translation_ray errors of a `bike8d evaluate` output."""
    m = json.load(open(Path(eval_dir) / "metrics.json"))
    ray = m.get("translation_ray")
    if not ray or ray.get("cross_range_rel") is None:
        raise SystemExit(f"{eval_dir}/metrics.json: no translation_ray (re-run bike8d evaluate)")
    return {"n": m["n"], **{k: m["mae"][k] for k in ("t_x", "t_y", "t_z")}, "range": ray["range_m"],
            "range_rel": ray["range_rel"], "cross": ray["cross_range_m"], "cross_rel": ray["cross_range_rel"]}


def paper_equivalent(Tg: np.ndarray, C: np.ndarray, range_rel: float, cross_rel: float,
                     seed: int = 0) -> dict:
    """World MAEs of errors of the given relative size along and across each sample's ray."""
    rng = np.random.default_rng(seed)
    ray = Tg - C
    dist = np.linalg.norm(ray, axis=1, keepdims=True)
    ray = ray / dist
    errs = []
    for _ in range(DRAWS):
        side = rng.normal(size=Tg.shape)
        side -= np.sum(side * ray, 1, keepdims=True) * ray
        side /= np.linalg.norm(side, axis=1, keepdims=True)
        sign = rng.choice([-1.0, 1.0], size=(len(Tg), 1))
        errs.append(dist * (sign * range_rel * ray + cross_rel * side))
    mae = np.abs(np.concatenate(errs)).mean(0)
    return {"t_x": mae[0], "t_y": mae[1], "t_z": mae[2]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper", required=True, metavar="EVAL_DIR")
    ap.add_argument("--random", nargs=2, required=True, metavar=("RANDVAL", "EVAL_DIR"))
    args = ap.parse_args()
    paper, rand = summary(args.paper), summary(args.random[1])
    Tg, C = truth(args.random[0])
    if len(Tg) != rand["n"]:
        raise SystemExit(f"{args.random[1]} evaluated {rand['n']} samples, {args.random[0]} has {len(Tg)}: "
                         "evaluate it with --split all")
    eq = paper_equivalent(Tg, C, paper["range_rel"], paper["cross_rel"])
    print("| set | n | t_x | t_y | t_z | range | range / distance | across the ray |")
    print("|---|---|---|---|---|---|---|---|")
    for name, m in (("paper camera", paper), ("random cameras", rand)):
        print(f"| {name} | {m['n']} | {m['t_x']:.3f} m | {m['t_y']:.3f} m | {m['t_z']:.3f} m"
              f" | {m['range']:.3f} m | {100 * m['range_rel']:.2f} % | {m['cross']:.3f} m |")
    print(f"| random cameras, paper-equivalent | {rand['n']} | {eq['t_x']:.3f} m | {eq['t_y']:.3f} m"
          f" | {eq['t_z']:.3f} m | — | {100 * paper['range_rel']:.2f} % | — |")
    ratio = {k: rand[k] / paper[k] for k in ("t_x", "t_y", "t_z", "range", "range_rel", "cross")}
    print(f"random / paper: t_x {ratio['t_x']:.2f}x, t_y {ratio['t_y']:.2f}x, t_z {ratio['t_z']:.2f}x, "
          f"range {ratio['range']:.2f}x (relative {ratio['range_rel']:.2f}x), across {ratio['cross']:.2f}x; "
          f"paper-equivalent / paper: t_x {eq['t_x'] / paper['t_x']:.2f}x, "
          f"t_y {eq['t_y'] / paper['t_y']:.2f}x")


if __name__ == "__main__":
    main()
