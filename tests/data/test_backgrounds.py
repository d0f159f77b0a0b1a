"""The background bank: its manifest, scripts/backgrounds.py offline, and sampling from the built folder."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bike8d.data.composite import Backgrounds
from tests.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = ROOT / "benchmarks" / "backgrounds" / "manifest.json"


def _script():
    return load_script("scripts/backgrounds.py", "backgrounds_script")


bg = _script()


def test_manifest_schema_and_licences():
    doc = json.loads(MANIFEST.read_text())
    photos = bg.check_manifest(doc)
    assert 40 <= len(photos) <= 150
    for p in photos:
        assert len(p["commit"]) == 40 and len(p["sha256"]) == 64 and p["licence"] and p["tags"]
        assert isinstance(p["open"], bool) and p["licence_note"]
        assert min(p["width"], p["height"]) >= 512, p["name"]
    tags = {t for p in photos for t in p["tags"]}
    assert {"street", "road", "night", "rain", "snow"} <= tags
    # research-only licences are never marked open (they may not be redistributed)
    research_only = ("Cityscapes terms of use", "BDD100K licence")
    assert not any(p["open"] for p in photos if p["licence"] in research_only)
    # no photo committed to the repository: every one is fetched by the manifest
    assert not list(MANIFEST.parent.glob("*.jp*g")) and not list(MANIFEST.parent.glob("*.png"))


def test_check_manifest_names_the_bad_entry():
    good = json.loads(MANIFEST.read_text())["photos"][0]
    with pytest.raises(ValueError, match="commit must be 40"):
        bg.check_manifest({"photos": [dict(good, commit="abc")]})
    with pytest.raises(ValueError, match="missing \\['licence'\\]"):
        bg.check_manifest({"photos": [{k: v for k, v in good.items() if k != "licence"}]})
    with pytest.raises(ValueError, match="duplicate"):
        bg.check_manifest({"photos": [good, dict(good)]})


def _photo(path: Path, w: int, h: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 256, (h, w, 3), dtype=np.uint8)).save(path, quality=95)
    return path.read_bytes()


@pytest.fixture
def tiny_bank(tmp_path):
    """Three source photos in tmp_path/src and a manifest naming them plus one that is nowhere."""
    src = tmp_path / "src"
    src.mkdir()
    photos = []
    for i, (w, h) in enumerate([(1600, 900), (640, 480), (300, 1200), (800, 600)]):
        data = _photo(src / f"download_{i}.jpg", w, h, i)
        photos.append({"name": f"p{i}.jpg", "repo": "someone/repo", "path": f"img/{i}.jpg",
                       "commit": "a" * 40, "sha256": bg.sha256_bytes(data), "licence": "CC0-1.0",
                       "open": i != 1, "tags": ["street", "day"]})
    (src / "download_3.jpg").unlink()  # p3: no local copy
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"max_side": 1024, "jpeg_quality": 90, "photos": photos}))
    return tmp_path, manifest


def test_offline_build_from_folder_reports_missing_and_resumes(tiny_bank, capsys):
    tmp, manifest = tiny_bank
    out = tmp / "bank"
    rc = bg.main(["--manifest", str(manifest), "--out", str(out), "--from", str(tmp / "src"), "--no-fetch"])
    assert rc == 0
    msg = capsys.readouterr()
    assert "3 of 4 photos" in msg.out and "missing p3.jpg" in msg.err
    sizes = {n: Image.open(out / n).size for n in ("p0.jpg", "p1.jpg", "p2.jpg")}
    assert sizes == {"p0.jpg": (1024, 576), "p1.jpg": (640, 480), "p2.jpg": (256, 1024)}
    index = json.loads((out / "bank.json").read_text())
    assert [e["name"] for e in index["photos"]] == ["p0.jpg", "p1.jpg", "p2.jpg"]
    assert "p3.jpg" in index["missing"]
    raw = "https://raw.githubusercontent.com/someone/repo/" + "a" * 40 + "/img/"
    assert all(e["licence"] == "CC0-1.0" and e["source"].startswith(raw) for e in index["photos"])
    # resumable: a second run without sources keeps what is built and rewrites nothing
    stamp = (out / "p0.jpg").stat().st_mtime_ns
    assert bg.main(["--manifest", str(manifest), "--out", str(out), "--no-fetch"]) == 0
    assert "3 of 4 photos" in capsys.readouterr().out and (out / "p0.jpg").stat().st_mtime_ns == stamp
    # --open-only drops the photo whose licence is not open
    assert bg.main(["--manifest", str(manifest), "--out", str(out), "--no-fetch", "--open-only"]) == 0
    assert not (out / "p1.jpg").exists() and (out / "p0.jpg").exists()
    assert not list(out.glob(".tmp-*"))


def test_refuses_a_file_whose_hash_differs(tiny_bank, capsys, monkeypatch):
    tmp, manifest = tiny_bank
    doc = json.loads(manifest.read_text())
    doc["photos"][0]["sha256"] = "0" * 64  # the local file no longer matches the manifest
    manifest.write_text(json.dumps(doc))
    out = tmp / "bank"
    args = ["--manifest", str(manifest), "--out", str(out), "--from", str(tmp / "src"), "--no-fetch"]
    assert bg.main(args) == 0
    assert not (out / "p0.jpg").exists() and "missing p0.jpg" in capsys.readouterr().err
    # a downloaded file with the wrong hash is refused too (the download is stubbed: no network in tests)
    monkeypatch.setattr(bg, "download", lambda url, timeout=30.0: b"not the photo")
    built, missing = bg.build(bg.check_manifest(doc), tmp / "bank2", [], fetch=True)
    assert "refused" in missing["p0.jpg"] and not (tmp / "bank2" / "p0.jpg").exists()


def test_nothing_built_exits_non_zero(tiny_bank, capsys):
    tmp, manifest = tiny_bank
    assert bg.main(["--manifest", str(manifest), "--out", str(tmp / "empty"), "--no-fetch"]) == 1
    assert "no background photo could be built" in capsys.readouterr().err


def test_backgrounds_sample_from_the_built_folder(tiny_bank):
    tmp, manifest = tiny_bank
    out = tmp / "bank"
    bg.main(["--manifest", str(manifest), "--out", str(out), "--from", str(tmp / "src"), "--no-fetch",
             "--sheet", str(tmp / "sheet.jpg")])
    backgrounds = Backgrounds(str(out))
    assert sorted(Path(f).name for f in backgrounds.files) == ["p0.jpg", "p1.jpg", "p2.jpg"]
    rng = np.random.default_rng(0)
    for _ in range(4):
        img = backgrounds.sample(rng, 320, 240)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert Image.open(tmp / "sheet.jpg").size[0] > 0
