"""How much each pose parameter shows in the 2D keypoints, on a dataset's ground truth.

    python benchmarks/observability.py --data DATA [--num 600]

For every sample: the Jacobian of the 11 crop keypoints (px on the 512 crop I_b) with respect to the
eight parameters, by finite differences of the SPEC projection. "moves" = |d keypoints / d parameter|
(22 coordinates); "unique" = what is left of it once the other seven parameters are refitted to explain
it (least squares): the part of a change no other parameter can imitate. A parameter whose unique part
is small next to the keypoints' error cannot be read from them. Per degree / per 0.1 m.

"floor at s px": the mean absolute error the best estimator from the keypoints alone could reach if each
keypoint coordinate had Gaussian noise of s px: sqrt(2 / pi) x the posterior standard deviation of the
linearised problem (the canonical keypoints known exactly), with the SPEC domains as Gaussian priors of
the same standard deviation (uniform:
width / sqrt(12)); the trivial predictor's MAE is width / 4.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bike8d.geometry.camera import project
from bike8d.geometry.crop import crop_points
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.pose import DOMAIN_HIGH, DOMAIN_LOW, PARAMS, THETA_Y, TRANSLATION


def jacobians(kc, pose, K, C, box) -> np.ndarray:
    """(N, 22, 8) d crop keypoints (px) / d parameter (per degree, per 0.1 m)."""
    unit = np.array([0.1 if i in TRANSLATION else 1.0 for i in range(len(PARAMS))])
    eps = 1e-3 * unit

    def crop(p):
        return crop_points(project(repose(kc, p), K, C), box, 512).reshape(len(p), -1)

    base = crop(pose)
    cols = [
        (crop(pose + np.eye(len(PARAMS))[i] * eps[i]) - base) / eps[i] * unit[i] for i in range(len(PARAMS))
    ]
    return np.stack(cols, -1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--num", type=int, default=600)
    ap.add_argument("--split", default="val")
    args = ap.parse_args()
    ann = json.loads((Path(args.data) / "annotations.json").read_text())
    images = {i["id"]: i for i in ann["images"]}
    rows = [a for a in ann["annotations"] if a.get("split") == args.split][: args.num]
    pose = np.array([[a["pose8d"][p] for p in PARAMS] for a in rows])
    kc = np.array([a["keypoints_3d_canonical"] for a in rows])
    box = np.array([a["bbox"] for a in rows])
    K = np.array([images[a["image_id"]]["camera"]["K"] for a in rows])
    C = np.array([images[a["image_id"]]["camera"]["C"] for a in rows])
    J = jacobians(kc, pose, K, C, box)
    yaw = np.deg2rad(pose[:, THETA_Y])
    side, front = np.abs(np.cos(yaw)) > 0.7, np.abs(np.sin(yaw)) > 0.7
    print(f"n = {len(rows)} ({args.split}); keypoint motion on the 512 crop, px per degree / per 0.1 m\n")
    noise = (2.0, 6.0)
    width = np.array([DOMAIN_HIGH[i] - DOMAIN_LOW[i] for i in range(len(PARAMS))])
    unit = np.array([0.1 if i in TRANSLATION else 1.0 for i in range(len(PARAMS))])
    prior = np.diag((np.sqrt(12) * unit / width) ** 2)  # information of the domain, per unit
    floors = {}
    for s in noise:
        cov = np.linalg.inv(np.einsum("nki,nkj->nij", J, J) / s**2 + prior)  # (N, 8, 8)
        floors[s] = np.sqrt(2 / np.pi) * np.sqrt(np.diagonal(cov, axis1=1, axis2=2)).mean(0) * unit
    head = " | ".join(f"floor at {s:g} px" for s in noise)
    print(
        f"| parameter | moves | unique | unique, side views | unique, front/back views | {head} | trivial |"
    )
    print("|---" * (6 + len(noise)) + "|")
    for i, name in enumerate(PARAMS):
        others = [k for k in range(len(PARAMS)) if k != i]
        res = np.array(
            [
                np.linalg.norm(b - A @ np.linalg.lstsq(A, b, rcond=None)[0])
                for A, b in zip(J[:, :, others], J[:, :, i])
            ]
        )
        moves = np.linalg.norm(J[:, :, i], axis=1).mean()
        fl = " | ".join(f"{floors[s][i]:.3g}" for s in noise)
        print(
            f"| {name} | {moves:.2f} | {res.mean():.2f} | {res[side].mean():.2f} | {res[front].mean():.2f} | "
            f"{fl} | {width[i] / 4:.3g} |"
        )


if __name__ == "__main__":
    main()
