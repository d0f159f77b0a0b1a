"""Compare training recipes by several draws each: is a lever's effect larger than the spread of its runs?

    python benchmarks/recipe_draws.py \
        --recipe shipped SHIP_HELD,SHIP_LATER,SHIP_EVAL RERUN0_HELD,RERUN0_LATER,RERUN0_EVAL ... \
        --recipe lever  LEVER0_HELD,LEVER0_LATER,LEVER0_EVAL LEVER1_HELD,... [--out DRAWS.json]

Each `--recipe NAME DRAW [DRAW ...]` names a recipe and its draws (the same recipe run with other seeds).
A draw is a comma-joined list of output folders of one model:
- `benchmarks/real_photos.py --out` folders (one per photo set; their bicycles are pooled), and
- at most one `bike8d evaluate --out` folder (renders).

One draw of a recipe says little on 27 or 54 photographed bicycles: reruns of one recipe differ by as
much as most levers do (docs/results.md, "A soup of two clean-item runs"). So each draw gets:
- photos, pooled over its photo sets and averaged over the two boxes given (cyclist, bicycle): the mean
  and the median heading error, PCK@0.1 of the pose (labelled keypoints of all bicycles pooled); summed
  over sets and boxes: facing side right and front told from rear;
- renders: every SPEC MAE and ADD.
Each recipe: the mean and standard deviation over its draws. Each recipe after the first, against the
first: the difference of the means and Welch's t (the difference over its standard error, from the
draws' spread; |t| about 1 is what two draws of one recipe often give, about 2 or more starts to say
something), for every number above.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

from bike8d.atomic import write_json_atomic
from bike8d.errors import Bike8dError
from bike8d.metrics.evaluate_files import read_json

BOXES = ("cyclist", "bicycle")
PHOTO_LINES = ("mean_heading", "median_heading", "pck01_pose", "facing", "front_rear")


def _metrics(folder: str) -> dict:
    try:
        return read_json(os.path.join(folder, "metrics.json"), "a real_photos.py or bike8d evaluate output")
    except Bike8dError as e:
        raise SystemExit(str(e)) from None


def read_draw(spec: str) -> dict:
    """One draw: 'FOLDER[,FOLDER...]' -> {photos: {line: value}, renders: {name: MAE} or None}."""
    photo_sets, renders = [], None
    for folder in [f for f in spec.split(",") if f]:
        m = _metrics(folder)
        if "mae" in m:
            if renders is not None:
                raise SystemExit(f"draw {spec!r}: two bike8d evaluate folders; give one a draw")
            renders = {**m["mae"], **({"add": m["add"]} if "add" in m else {})}
        elif all(k in m and "per_bicycle" in m[k] for k in BOXES):
            photo_sets.append(m)
        else:
            raise SystemExit(f"{folder}/metrics.json: neither a real_photos.py output with per_bicycle "
                             f"records for both boxes {list(BOXES)} nor a bike8d evaluate output (mae)")
    return {"photos": pool_photos(photo_sets, spec) if photo_sets else None, "renders": renders}


def pool_photos(sets: list[dict], where: str) -> dict:
    """real_photos.py metrics of one model on several photo sets -> the pooled lines (see the module)."""
    per_box = []
    for box in BOXES:
        heading, labelled, hits, facing, front_rear = [], 0, 0, 0, 0
        for m in sets:
            pb = m[box]["per_bicycle"]
            heading += list(pb["heading_error"])
            labelled += int(sum(pb["labelled"]))
            hits += int(sum(pb["pck0.1_pose"]))
            facing += int(m[box]["facing_side_correct"][0])
            front_rear += int(m[box]["front_rear_correct"][0])
        if not heading or labelled == 0:
            raise SystemExit(f"draw {where!r}: no bicycles with the {box} box")
        per_box.append({"mean_heading": float(np.mean(heading)), "median_heading": float(np.median(heading)),
                        "pck01_pose": 100.0 * hits / labelled, "facing": facing, "front_rear": front_rear})
    averaged = ("mean_heading", "median_heading", "pck01_pose")
    out = {k: float(np.mean([b[k] for b in per_box])) for k in averaged}
    out.update({k: int(sum(b[k] for b in per_box)) for k in ("facing", "front_rear")})
    return out


def summarise(values: list[float]) -> dict:
    a = np.asarray(values, float)
    return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if len(a) > 1 else None, "n": len(a)}


def welch_t(a: list[float], b: list[float]) -> float | None:
    """(mean b - mean a) / sqrt(var a / n_a + var b / n_b); None without two draws on each side."""
    if len(a) < 2 or len(b) < 2:
        return None
    se = math.sqrt(np.var(a, ddof=1) / len(a) + np.var(b, ddof=1) / len(b))
    return float((np.mean(b) - np.mean(a)) / se) if se > 0 else None


def _lines(draws: list[dict]) -> dict[str, list[float]]:
    """{line: one value a draw} for the lines every draw of the recipe has."""
    out: dict[str, list[float]] = {}
    photos = [d["photos"] for d in draws]
    if all(p is not None for p in photos):
        out.update({k: [p[k] for p in photos] for k in PHOTO_LINES})
    renders = [d["renders"] for d in draws]
    if all(r is not None for r in renders):
        for k in renders[0]:
            if all(k in r for r in renders):
                out[f"renders_{k}"] = [r[k] for r in renders]
    return out


def compare(recipes: list[tuple[str, list[dict]]]) -> dict:
    """{recipes: {name: {line: summary}}, against_first: {name: {line: {diff, t}}}}."""
    lines = {name: _lines(draws) for name, draws in recipes}
    out = {"recipes": {n: {k: summarise(v) for k, v in ls.items()} for n, ls in lines.items()},
           "against_first": {}}
    first, ref = recipes[0][0], lines[recipes[0][0]]
    for name, _ in recipes[1:]:
        out["against_first"][name] = {
            k: {"diff": float(np.mean(v) - np.mean(ref[k])), "t": welch_t(ref[k], v)}
            for k, v in lines[name].items() if k in ref
        }
    out["first"] = first
    return out


def markdown(recipes: list[tuple[str, list[dict]]], result: dict) -> str:
    names = [k for k in next(iter(result["recipes"].values()))]
    for r in result["recipes"].values():
        names = [k for k in names if k in r]
    rows = ["| recipe | draws | " + " | ".join(names) + " |", "|---" * (len(names) + 2) + "|"]
    for name, draws in recipes:
        s = result["recipes"][name]
        cells = [f"{s[k]['mean']:.4g}" + (f" ± {s[k]['sd']:.2g}" if s[k]["sd"] is not None else "")
                 for k in names]
        rows.append(f"| {name} | {len(draws)} | " + " | ".join(cells) + " |")
    for name, d in result["against_first"].items():
        cells = [f"{d[k]['diff']:+.3g}" + (f" (t {d[k]['t']:+.1f})" if d[k]["t"] is not None else "")
                 if k in d else "" for k in names]
        rows.append(f"| {name} − {result['first']} | | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", nargs="+", action="append", required=True, metavar=("NAME", "DRAW"),
                    help="a recipe's name, then one comma-joined list of output folders per draw")
    ap.add_argument("--out", help="write the comparison as JSON here")
    a = ap.parse_args(argv)
    recipes = []
    for r in a.recipe:
        if len(r) < 2:
            ap.error(f"--recipe {r[0]}: give at least one draw after the name")
        recipes.append((r[0], [read_draw(d) for d in r[1:]]))
    if len({n for n, _ in recipes}) < len(recipes):
        ap.error("--recipe: two recipes share a name")
    result = compare(recipes)
    print(markdown(recipes, result))
    if a.out:
        write_json_atomic(a.out, {**result, "draws": {n: d for n, d in recipes}})
        print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
