"""`bike8d preview`: a contact sheet of a small rendered dataset."""

import numpy as np
from PIL import Image

from bike8d.cli import main
from bike8d.data.synth import SynthConfig, synthesize


def test_preview_sheet(tmp_path):
    data = tmp_path / "ds"
    synthesize(SynthConfig(out=str(data), num=4, seed=0, bikes=("road-1",), size=96, progress=False))
    out = tmp_path / "sheet.png"
    assert main(["preview", str(data), "--out", str(out), "--num", "4"]) == 0
    sheet = np.asarray(Image.open(out))
    assert sheet.shape == (512, 512, 3)
    assert (np.abs(sheet.astype(int) - [0, 200, 60]).sum(-1) < 30).any()  # green visible keypoints drawn
    assert main(["preview", str(tmp_path / "missing"), "--out", str(out)]) == 2
