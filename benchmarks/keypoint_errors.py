"""Per-keypoint 2D error of a predictions file: median |keypoints_2d - label| / box side, over vis > 0.

    python benchmarks/keypoint_errors.py --data DATA --pred RUN/predictions.json [--split val]

Two rows: as named (SPEC left/right), and with each left/right pair scored under its better assignment
(how well the two pedals / handles are *found*, whatever they are called). Markdown out, for docs/.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bike8d.kinematics.keypoints import FLIP_PAIRS, NAMES


def errors(annotations: dict, predictions: list[dict], split: str) -> tuple[np.ndarray, np.ndarray]:
    """-> (named, either) errors (N, 11) in box sides, NaN where the label has vis 0."""
    by_id = {p["image_id"]: p for p in predictions}
    named, either = [], []
    for a in annotations["annotations"]:
        p = by_id.get(a["image_id"])
        if p is None or a.get("split", split) != split:
            continue
        gt = np.asarray(a["keypoints"], float).reshape(-1, 3)
        uv = np.where(gt[:, 2:] > 0, gt[:, :2], np.nan)
        kp = np.asarray(p["keypoints_2d"], float)
        side = max(a["bbox"][2], a["bbox"][3])
        e = np.linalg.norm(kp - uv, axis=1) / side
        es = e.copy()
        for i, j in FLIP_PAIRS:
            sw = np.array([np.linalg.norm(kp[i] - uv[j]), np.linalg.norm(kp[j] - uv[i])]) / side
            if np.nansum(sw) < np.nansum(e[[i, j]]):
                es[[i, j]] = sw
        named.append(e)
        either.append(es)
    return np.array(named), np.array(either)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder (annotations.json)")
    ap.add_argument("--pred", required=True, help="predictions.json")
    ap.add_argument("--split", default="val")
    args = ap.parse_args()
    ann = json.loads((Path(args.data) / "annotations.json").read_text())
    named, either = errors(ann, json.loads(Path(args.pred).read_text()), args.split)
    print(f"n = {len(named)} ({args.split}); median 2D error / box side\n")
    print("| | " + " | ".join(NAMES) + " |")
    print("|---" * (len(NAMES) + 1) + "|")
    for row, e in (("as named", named), ("either way round", either)):
        print(f"| {row} | " + " | ".join(f"{v:.3f}" for v in np.nanmedian(e, 0)) + " |")


if __name__ == "__main__":
    main()
