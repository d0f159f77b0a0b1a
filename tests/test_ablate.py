"""`bike8d ablate`: each row trains with its terms switched off; the Table 4 file carries their numbers."""

import json

import yaml

from bike8d.ablate import ablate
from bike8d.model.checkpoint import read_checkpoint
from tests.model.toydata import TINY_MODEL, make_synthetic_set


def test_ablate_two_rows_and_resume(tmp_path):
    data = make_synthetic_set(tmp_path / "synth", n=24)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"model": TINY_MODEL, "train": {"epochs": 1, "batch_size": 6,
                                                                  "progress": False}}))
    out = tmp_path / "abl"
    path = ablate(str(cfg), data, str(out), rows=("full", "6d"))
    text = open(path).read()
    rows = json.loads((out / "ablation.json").read_text())
    assert set(rows) == {"full", "6d"}
    assert f"{rows['full']['add']:.3f}" in text and "*paper 6d*" in text
    _, meta = read_checkpoint(out / "6d" / "last.safetensors")
    assert meta["config"]["loss"]["disabled"] == ["ps", "3D", "2DK", "2Dcon", "aux"]
    # A finished row is not trained again.
    before = (out / "full" / "metrics.json").stat().st_mtime_ns
    ablate(str(cfg), data, str(out), rows=("full",))
    assert (out / "full" / "metrics.json").stat().st_mtime_ns == before
