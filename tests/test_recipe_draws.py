"""benchmarks/recipe_draws.py: pooling a model's photo sets, the draws' spread and Welch's t, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.scripts import load_script

rd = load_script("benchmarks/recipe_draws.py")


def photos(folder: Path, headings, labelled, hits, facing=(3, 4), front_rear=(1, 2)) -> str:
    """A real_photos.py-like metrics.json: the same per-bicycle numbers for both boxes."""
    box = {"facing_side_correct": list(facing), "front_rear_correct": list(front_rear),
           "per_bicycle": {"heading_error": list(headings), "labelled": list(labelled),
                           "pck0.1_pose": list(hits)}}
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"cyclist": box, "bicycle": box}))
    return str(folder)


def renders(folder: Path, theta_y: float) -> str:
    folder.mkdir(parents=True)
    metrics = {"mae": {"theta_y": theta_y, "t_z": 0.3}, "add": 0.4, "n": 9}
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return str(folder)


def test_a_draw_pools_its_photo_sets(tmp_path):
    a = photos(tmp_path / "a", [10, 20], [10, 10], [5, 6])
    b = photos(tmp_path / "b", [90], [8], [1], facing=(1, 1), front_rear=(0, 1))
    d = rd.read_draw(f"{a},{b},{renders(tmp_path / 'v', 12.0)}")
    p = d["photos"]
    assert p["mean_heading"] == pytest.approx(40.0)  # (10 + 20 + 90) / 3, alike for both boxes
    assert p["median_heading"] == pytest.approx(20.0)
    assert p["pck01_pose"] == pytest.approx(100 * 12 / 28)  # keypoints pooled, not the sets' shares
    assert p["facing"] == 2 * (3 + 1) and p["front_rear"] == 2 * (1 + 0)  # summed over sets and boxes
    assert d["renders"] == {"theta_y": 12.0, "t_z": 0.3, "add": 0.4}


def test_recipes_against_the_first_welch_t(tmp_path):
    def draw(i, h, ty):
        return rd.read_draw(f"{photos(tmp_path / f'p{i}', [h], [10], [5])},{renders(tmp_path / f'r{i}', ty)}")
    ref, new = [40.0, 44.0, 42.0], [38.0, 39.0]
    recipes = [("ref", [draw(i, h, 16.0 + i) for i, h in enumerate(ref)]),
               ("new", [draw(10 + i, h, 18.0) for i, h in enumerate(new)])]
    out = rd.compare(recipes)
    assert out["recipes"]["ref"]["mean_heading"]["mean"] == pytest.approx(42.0)
    assert out["recipes"]["ref"]["mean_heading"]["sd"] == pytest.approx(2.0)
    t = (np.mean(new) - 42.0) / math.sqrt(4.0 / 3 + np.var(new, ddof=1) / 2)
    got = out["against_first"]["new"]
    assert got["mean_heading"]["diff"] == pytest.approx(-3.5) and got["mean_heading"]["t"] == pytest.approx(t)
    assert got["renders_theta_y"]["diff"] == pytest.approx(1.0)
    assert got["renders_t_z"]["t"] is None  # no spread on either side: no t
    assert "| new − ref |" in rd.markdown(recipes, out)
    assert rd.welch_t([1.0], [2.0, 3.0]) is None  # one draw: no spread to judge by


def test_bad_input_names_the_file(tmp_path):
    with pytest.raises(SystemExit, match="nope/metrics.json: no such file"):
        rd.read_draw(str(tmp_path / "nope"))
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / "metrics.json").write_text(json.dumps({"cyclist": {}}))
    with pytest.raises(SystemExit, match="odd/metrics.json: neither"):
        rd.read_draw(str(tmp_path / "odd"))
    v1, v2 = renders(tmp_path / "v1", 1.0), renders(tmp_path / "v2", 2.0)
    with pytest.raises(SystemExit, match="two bike8d evaluate folders"):
        rd.read_draw(f"{v1},{v2}")
    with pytest.raises(SystemExit):
        rd.main(["--recipe", "lonely"])
