"""`bike8d reproduce` end to end on a tiny recipe: every stage runs, the report names itself, it resumes."""

import os

import pytest

from bike8d import reproduce as rp


@pytest.mark.slow
def test_reproduce_tiny_end_to_end_and_resume(tmp_path, monkeypatch):
    tiny = rp.Recipe("quick", ("--num", "40", "--seed", "3", "--rider-fraction", "0.25", "--size", "128"),
                     "quick.yaml", train_overrides=("train.epochs=1", "train.progress=false",
                                                    "train.batch_size=8", "train.num_workers=0"))
    monkeypatch.setitem(rp.RECIPES, "quick", tiny)
    work = str(tmp_path / "work")
    path = rp.reproduce("quick", work)
    assert path == os.path.join(work, "report", "report.md")
    text = open(path).read()
    assert "Table 1" in text and "rigid template + PnP" in text
    assert "trivial (domain centres)" in text
    for stage in ("synth", "train", "evaluate", "baseline", "trivial", "report"):
        assert os.path.exists(os.path.join(work, ".stages", f"{stage}.done"))
    # `bike8d report` on the work folder and on the train run folder (dataset from its summary).
    from bike8d.cli import main

    assert main(["report", work, "--out", str(tmp_path / "r1")]) == 0
    assert "trivial (domain centres)" in (tmp_path / "r1" / "report.md").read_text()
    assert main(["report", os.path.join(work, "run"), "--out", str(tmp_path / "r2"),
                 "--baseline", os.path.join(work, "baseline")]) == 0
    assert "rigid template + PnP, network 2D" in (tmp_path / "r2" / "report.md").read_text()
    # A re-run skips every finished stage: the report is not rewritten.
    before = os.stat(path).st_mtime_ns
    assert rp.reproduce("quick", work) == path
    assert os.stat(path).st_mtime_ns == before


def test_configs_are_found():
    assert rp.config_path("quick.yaml").endswith(os.path.join("configs", "quick.yaml"))
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match="nope.yaml"):
        rp.config_path("nope.yaml")


def test_full_refuses_early_without_the_sam_checkpoint(tmp_path):
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match="sam_vit_b_01ec64.pth"):
        rp.reproduce("full", str(tmp_path / "w"), ["model.sam_checkpoint=/nowhere/sam.pth"])
    assert not (tmp_path / "w" / "data").exists()  # nothing rendered
