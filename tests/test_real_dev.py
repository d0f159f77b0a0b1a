"""The real-photo dev set (benchmarks/real_dev/) and its benchmark's scoring."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bike8d.data.coco import load_dataset
from bike8d.kinematics.keypoints import NAMES
from tests.scripts import load_script

ROOT = Path(__file__).resolve().parent.parent
LABELS = json.loads((ROOT / "benchmarks" / "real_dev" / "labels.json").read_text())
VIEWS = {"side", "three_quarter", "front", "rear"}


def test_labels_complete_and_plausible():
    assert len(LABELS) >= 25 and sum(len(p["bicycles"]) for p in LABELS) >= 40
    views = {b["view"] for p in LABELS for b in p["bicycles"]}
    assert views == VIEWS
    assert {b["rider"] for p in LABELS for b in p["bicycles"]} == {True, False}
    for p in LABELS:
        src = p["source"]
        assert src["repo"].count("/") == 1 and len(src["commit"]) == 40 and src["path"] and src["licence"]
        assert len(p["sha256"]) == 64
        for b in p["bicycles"]:
            x, y, w, h = b["bbox_bicycle"]
            assert (
                w > 0
                and h > 0
                and x >= -1
                and y >= -1
                and x + w <= p["width"] + 1
                and y + h <= p["height"] + 1
            )
            if b["bbox_cyclist"]:
                cx, cy, cw, ch = b["bbox_cyclist"]
                assert (
                    cx <= x + 1 and cy <= y + 1 and cx + cw >= x + w - 1 and cy + ch >= y + h - 1
                )  # covers it
            _check_labelling(p, b)
            if "second" in b:  # the independent second labelling (held-out part): the same checks
                assert p["split"] == "val", p["file_name"]
                _check_labelling(p, b["second"])
    assert sum("second" in b for p in LABELS if p["split"] == "val" for b in p["bicycles"]) == sum(
        len(p["bicycles"]) for p in LABELS if p["split"] == "val"
    )  # every held-out bicycle labelled twice


def _check_labelling(p: dict, b: dict) -> None:
    """The 11 keypoints by name, inside the photo, enough of them placed, the wheels and the grips on
    the sides that the labelling's heading puts them on."""
    assert list(b["keypoints"]) == list(NAMES), p["file_name"]
    assert -180 <= b["heading_deg"] <= 180 and b["view"] in VIEWS, p["file_name"]
    k = np.array(list(b["keypoints"].values()), float)
    on = k[:, 2] > 0
    assert on.sum() >= 5, p["file_name"]
    assert (
        (k[on, 0] >= 0).all() and (k[on, 0] <= p["width"]).all() and (k[on, 1] <= p["height"]).all()
    )
    front, rear = k[2], k[10]  # the front wheel lies on the side the heading points to
    if front[2] and rear[2] and abs(np.cos(np.radians(b["heading_deg"]))) > 0.5:
        assert np.sign(front[0] - rear[0]) == np.sign(np.cos(np.radians(b["heading_deg"]))), p[
            "file_name"
        ]
    # the bicycle's left (SPEC §1: body z; the camera sees the right side at heading 0) points
    # to the image's right by sin(heading): coming towards the camera, the left grip is on the right
    lh, rh = k[0], k[1]
    if lh[2] and rh[2] and abs(np.sin(np.radians(b["heading_deg"]))) > 0.5:
        assert np.sign(lh[0] - rh[0]) == np.sign(np.sin(np.radians(b["heading_deg"]))), p["file_name"]


def test_committed_photos_build_a_spec_dataset(tmp_path):
    committed = [p for p in LABELS if p["committed"]]
    assert committed, "no photo of the dev set is committed"
    out = tmp_path / "dev"
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "real_dev.py"), "--out", str(out), "--no-fetch"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert f"{len(committed)} of {len(LABELS)} photos" in r.stdout
    ds = load_dataset(str(out))  # bike8d's own SPEC §5 reader accepts it
    assert len(ds) == sum(len(p["bicycles"]) for p in committed)
    assert all(s.bbox_bicycle is not None for s in ds.samples)
    by_photo = {p["file_name"]: p["split"] for p in committed}  # each photo's part, on all its bicycles
    assert all(s.split == by_photo[Path(s.file_name).name] for s in ds.samples)


def test_split_holds_out_whole_photos_of_every_view():
    parts = {p["split"] for p in LABELS}
    assert parts == {"train", "val"}
    for part in parts:
        bikes = [b for p in LABELS if p["split"] == part for b in p["bicycles"]]
        assert {b["view"] for b in bikes} == VIEWS, part  # front and rear views on both sides
        assert len(bikes) >= 20


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks/real_photos.py")


def test_benchmark_scoring_known_values(bench):
    kp = [[100.0, 100.0, 2]] * 11
    anns = [
        {"heading_deg": 10, "view": "side", "keypoints": sum(kp, []), "bbox_bicycle": [0, 0, 200, 100]},
        {"heading_deg": 90, "view": "front", "keypoints": sum(kp, []), "bbox_bicycle": [0, 0, 100, 50]},
    ]
    preds = [
        {"heading_deg": -170, "keypoints_2d": [[100.0, 115.0]] * 11, "keypoints_3d": [[0, 0, 0]] * 11},
        {"heading_deg": 60, "keypoints_2d": [[100.0, 115.0]] * 11, "keypoints_3d": [[0, 0, 0]] * 11},
    ]
    from bike8d.geometry.camera import Camera

    m = bench.score(preds, anns, [Camera(K=np.eye(3))] * 2)
    assert m["facing_side_correct"] == [0, 1]  # 10 vs -170: the wrong side
    assert m["front_rear_correct"] == [1, 1]  # 90 vs 60: both towards the camera
    assert m["heading_error_median"] == pytest.approx(105.0)  # median of 180 and 30
    # 15 px off: within 0.1 of a 200 px side, not of a 100 px side; within 0.2 of both
    assert m["pck0.1_net"] == pytest.approx(0.5) and m["pck0.2_net"] == pytest.approx(1.0)


def test_benchmark_matches_detections_to_labels_once_each_best_first(bench):
    labels = [[0, 0, 100, 100], [90, 0, 100, 100], [500, 500, 10, 10]]
    dets = [[95, 0, 100, 100], [5, 0, 100, 100], [0, 0, 30, 30]]
    # det 0 overlaps both labels; label 1 takes it (IoU 0.90 > 0.68), label 0 then det 1 (0.90);
    # det 2 (IoU 0.09 with label 0) and the far label stay unmatched
    assert bench.match(labels, dets) == [1, 0, None]
    assert bench.match(labels, []) == [None, None, None]
    assert bench.match([[0, 0, 100, 100]], [[40, 0, 100, 100]]) == [None]  # IoU 0.43 < MATCH_IOU


def test_benchmark_scores_pairs_either_way_round(bench):
    labels = np.array([[10.0 * k, 50.0, 2] for k in range(11)])
    pred = labels[:, :2].copy()
    pred[[0, 1]] = pred[[1, 0]]  # the handles found, named the other way round
    pred[5] = [500.0, 500.0]  # one pedal far off: its pair stays as named
    ann = {"heading_deg": 0, "view": "side", "keypoints": labels.ravel().tolist(),
           "bbox_bicycle": [0, 0, 100, 60]}
    p = {"heading_deg": 0, "keypoints_2d": pred.tolist(), "keypoints_3d": [[0, 0, 0]] * 11}
    from bike8d.geometry.camera import Camera

    m = bench.score([p], [ann], [Camera(K=np.eye(3))])
    assert m["pck0.1_net"] == pytest.approx(8 / 11)  # both handles (10 px apart: 0.1 side) and a pedal off
    assert m["pck0.1_net_either"] == pytest.approx(10 / 11)  # the handles count, the far pedal does not


def _per(errors, hits, labelled=11):
    n = len(errors)
    return {"id": list(range(n)), "heading_error": list(errors), "labelled": [labelled] * n,
            **{k: list(hits) for k in ("pck0.1_pose", "pck0.1_net", "pck0.1_pose_either",
                                       "pck0.1_net_either")}}


def test_benchmark_intervals_bracket_the_estimate(bench):
    rng = np.random.default_rng(1)
    per = _per(rng.uniform(0, 180, 27), rng.integers(0, 12, 27))
    ci = bench.intervals(per)
    median = float(np.median(per["heading_error"]))
    pck = sum(per["pck0.1_net"]) / (11 * 27)
    assert ci["heading_error_median"][0] <= median <= ci["heading_error_median"][1]
    assert ci["pck0.1_net"][0] <= pck <= ci["pck0.1_net"][1]
    assert ci["heading_error_median"][1] - ci["heading_error_median"][0] > 5  # 27 spread-out errors: wide
    flat = bench.intervals(_per([20.0] * 27, [5] * 27))
    assert flat["heading_error_median"] == [20.0, 20.0] and flat["pck0.1_pose"] == pytest.approx([5 / 11] * 2)


def test_benchmark_paired_comparison_known_values(bench):
    rng = np.random.default_rng(2)
    errors, hits = rng.uniform(0, 180, 27), rng.integers(0, 11, 27)
    b = _per(errors, hits)
    same = bench.paired(b, b)
    assert same["heading_error_median"] == {"difference": 0.0, "ci90": [0.0, 0.0], "a_better": 0.0}
    # A: every bicycle 10 deg better and one more keypoint within 0.1: a sure gain on any resample
    a = _per(errors - 10, hits + 1)
    res = bench.paired(a, b)
    assert res["heading_error_median"]["difference"] == pytest.approx(-10.0)
    assert res["heading_error_median"]["ci90"] == pytest.approx([-10.0, -10.0])
    assert res["heading_error_median"]["a_better"] == 1.0
    assert res["pck0.1_net"]["difference"] == pytest.approx(1 / 11) and res["pck0.1_net"]["a_better"] == 1.0
    with pytest.raises(SystemExit, match="different bicycles"):
        bench.paired(_per(errors[:26], hits[:26]), b)


def _twice_labelled(offsets, heading2=(10, 90), view2=("side", "front")):
    """Two annotations labelled twice: the first labelling all 11 points at (100, 100) on a 100 px box,
    the second each point moved right by offsets[j] px (None: not placed), headings 0 / 90 first."""
    first = [[100.0, 100.0, 2]] * 11
    second = [[100.0 + o, 100.0, 2] if o is not None else [0.0, 0.0, 0] for o in offsets]
    return [
        {"id": i + 1, "heading_deg": h, "view": v, "keypoints": sum(first, []),
         "bbox_bicycle": [0, 0, 100, 60], "keypoints_second": sum(second, []), "heading_deg_second": h2,
         "view_second": v2}
        for i, (h, v, h2, v2) in enumerate(zip((0, 90), ("side", "front"), heading2, view2))
    ]


@pytest.fixture(scope="module")
def agree():
    return load_script("benchmarks/label_agreement.py")


def test_label_agreement_known_values(agree):
    # 4 points 3 px apart, 4 points 8 px, 2 points 15 px (of a 100 px side), one the second did not place
    offsets = [3, 3, 3, 3, 8, 8, 8, 8, 15, 15, None]
    m = agree.agreement(_twice_labelled(offsets, heading2=(-170, 60), view2=("side", "rear")), draws=200)
    assert m["per_keypoint"]["left_handle"]["median"] == pytest.approx(0.03)
    assert m["per_keypoint"]["rear_wheel_center"] == {
        "first": 2, "second": 0, "both": 0, "median": None, "within0.05": None, "within0.1": None,
        "within0.2": None}
    assert m["both_placed"]["within0.05"] == pytest.approx(0.4) and m["both_placed"]["within0.1"] == 0.8
    # the benchmark's count against the first: 22 placed, 16 within 0.1, the unplaced pair are misses
    assert m["pck0.1_against_first"] == pytest.approx(16 / 22)
    assert m["pck0.2_against_first"] == pytest.approx(20 / 22)
    assert m["pck0.1_against_second"] == pytest.approx(16 / 20)  # the second placed 20
    assert m["pck0.1_against_first_ci90"] == pytest.approx([16 / 22] * 2)  # the same on every bicycle
    h = m["heading"]  # 0 vs -170: 170 apart, the other side; 90 vs 60: 30 apart, both coming
    assert h["median"] == pytest.approx(100.0) and h["max"] == pytest.approx(170.0)
    assert h["facing_side_same"] == [0, 1] and h["front_rear_same"] == [1, 1]
    assert m["views_same"] == 1
    with pytest.raises(ValueError, match=r"annotations \[7\] have no second labelling"):
        agree.agreement([{"id": 7, "keypoints": []}])


def test_benchmark_scores_against_the_second_or_the_mean_labelling(bench):
    anns = _twice_labelled([10] * 10 + [None], heading2=(20, -170))
    second = bench.labelled_as(anns, "second")
    assert second[0]["keypoints"][:3] == [110.0, 100.0, 2] and second[0]["keypoints"][-3:] == [0.0, 0.0, 0]
    assert second[1]["heading_deg"] == -170 and second[1]["view"] == "front"
    mean = bench.labelled_as(anns, "mean")
    k = np.asarray(mean[0]["keypoints"]).reshape(-1, 3)
    assert k[0].tolist() == [105.0, 100.0, 2]  # placed by both: halfway
    assert k[10].tolist() == [100.0, 100.0, 2]  # by the first alone: where it put it
    assert mean[0]["heading_deg"] == pytest.approx(10.0)  # 0 and 20
    assert mean[1]["heading_deg"] == 90  # 90 and -170 are more than 90 apart: the first's
    assert bench.labelled_as(anns, "first") is anns
    with pytest.raises(SystemExit, match=r"annotations \[3\] have no second labelling"):
        bench.labelled_as([{"id": 3, "keypoints": []}], "mean")


def test_dev_set_carries_the_second_labelling(tmp_path):
    mod = load_script("scripts/real_dev.py")
    photo = json.loads(json.dumps(next(p for p in LABELS if p["split"] == "val")))
    b = photo["bicycles"][0]
    moved = {n: ([u + 1, v, vis] if vis else [0, 0, 0]) for n, (u, v, vis) in b["keypoints"].items()}
    b["second"] = {"view": "rear", "heading_deg": -75, "keypoints": moved}
    ann = mod.coco([photo], {photo["file_name"]})["annotations"][0]
    first = np.asarray(ann["keypoints"], float).reshape(-1, 3)
    second = np.asarray(ann["keypoints_second"], float).reshape(-1, 3)
    assert (second[:, 0] - first[:, 0] == np.where(first[:, 2] > 0, 1, 0)).all()
    assert ann["heading_deg_second"] == -75 and ann["view_second"] == "rear"
    del photo["bicycles"][0]["second"]
    assert "keypoints_second" not in mod.coco([photo], {photo["file_name"]})["annotations"][0]


def test_merge_second_adds_labellings_and_refuses_bad_ones(tmp_path, monkeypatch):
    mod = load_script("scripts/real_dev.py")
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps(LABELS))
    monkeypatch.setattr(mod, "LABELS", labels)
    photo = next(p for p in LABELS if p["split"] == "val")
    kp = {n: [10, 20, 2] for n in NAMES}
    part = tmp_path / "second.json"
    entry = {"index": 0, "view": "side", "heading_deg": 15, "keypoints": kp}
    part.write_text(json.dumps([{"file_name": photo["file_name"], "bicycles": [entry]}]))
    mod.merge_second([part])
    merged = {p["file_name"]: p for p in json.loads(labels.read_text())}
    assert merged[photo["file_name"]]["bicycles"][0]["second"] == {"view": "side", "heading_deg": 15,
                                                                   "keypoints": kp}
    before = labels.read_text()
    for bad, message in (({"index": 9}, "bicycle index 9 out of range"),
                         ({"keypoints": {"seat": [1, 2, 2]}}, "keypoints must name"),
                         ({"view": "top"}, "view 'top'")):
        entry = {"index": 0, "view": "side", "heading_deg": 15, "keypoints": kp, **bad}
        part.write_text(json.dumps([{"file_name": photo["file_name"], "bicycles": [entry]}]))
        with pytest.raises(SystemExit, match=message):
            mod.merge_second([part])
        assert labels.read_text() == before  # nothing written on error
    part.write_text(json.dumps([{"file_name": "nope.jpg", "bicycles": []}]))
    with pytest.raises(SystemExit, match="nope.jpg: no such photo"):
        mod.merge_second([part])


def test_merge_puts_keypoints_in_spec_order_and_refuses_missing_names(tmp_path, monkeypatch):
    """A labeller's file may list the keypoints in any order; labels.json keeps SPEC §3's."""
    mod = load_script("scripts/real_dev.py")
    labels = tmp_path / "labels.json"
    labels.write_text("[]")
    monkeypatch.setattr(mod, "LABELS", labels)
    images = tmp_path / "images"
    images.mkdir()
    dog = ROOT / "benchmarks" / "real_dev" / "images" / "b_darknet_dog.jpg"
    (images / "n_new.jpg").write_bytes(dog.read_bytes())
    photo = json.loads(json.dumps(next(p for p in LABELS if p["file_name"] == "b_darknet_dog.jpg")))
    photo["file_name"] = "n_new.jpg"
    del photo["sha256"]
    kp = photo["bicycles"][0]["keypoints"]
    photo["bicycles"][0]["keypoints"] = {n: kp[n] for n in reversed(NAMES)}
    part = tmp_path / "part.json"
    part.write_text(json.dumps([photo]))
    mod.merge([part], [images])
    merged = json.loads(labels.read_text())[0]
    got = merged["bicycles"][0]["keypoints"]
    assert list(got) == list(NAMES) and got == kp
    assert len(merged["sha256"]) == 64
    del photo["bicycles"][0]["keypoints"]["seat"]
    part.write_text(json.dumps([photo]))
    with pytest.raises(SystemExit, match="keypoints must name"):
        mod.merge([part], [images])


def test_stored_gives_back_the_labelled_bytes_of_each_storing():
    """A source file's bytes become the labelled copy whichever way it was stored: the file itself, one
    JPEG q90 save at the recorded scale, or that saved again; another encoder's bytes fall back to the
    single save at the labelled size."""
    import hashlib
    import io

    from PIL import Image

    mod = load_script("scripts/real_dev.py")
    raw = (ROOT / "benchmarks" / "real_dev" / "images" / "b_darknet_dog.jpg").read_bytes()
    w, h = Image.open(io.BytesIO(raw)).size
    half = {"scale": 0.5, "width": w // 2, "height": h // 2}
    once = mod.stored(raw, {**half, "sha256": "0" * 64})  # no match: the single save
    assert Image.open(io.BytesIO(once)).size == (w // 2, h // 2) and once != raw
    buf = io.BytesIO()
    Image.open(io.BytesIO(once)).save(buf, format="JPEG", quality=90)
    twice = buf.getvalue()
    assert twice != once
    sha = lambda b: hashlib.sha256(b).hexdigest()  # noqa: E731
    assert mod.stored(raw, {"scale": 1.0, "width": w, "height": h, "sha256": sha(raw)}) == raw
    assert mod.stored(raw, {**half, "sha256": sha(once)}) == once
    assert mod.stored(raw, {**half, "sha256": sha(twice)}) == twice
    # a photo being labelled (no sha256 yet): a JPEG at scale 1 is kept as it is, anything else saved once
    assert mod.stored(raw, {"scale": 1.0}) == raw
    assert mod.stored(raw, half) == once
    png = io.BytesIO()
    Image.open(io.BytesIO(raw)).save(png, format="PNG")
    from_png = mod.stored(png.getvalue(), {"scale": 1.0})
    assert from_png[:3] == b"\xff\xd8\xff" and Image.open(io.BytesIO(from_png)).size == (w, h)


def test_source_urls_are_quoted():
    """Every labelled photo's raw URL is one urllib accepts (a path with a space once broke the build)."""
    import urllib.parse

    mod = load_script("scripts/real_dev.py")
    assert any(" " in p["source"]["path"] for p in LABELS)  # the case that broke it is still in the set
    for p in LABELS:
        url, src = mod.raw_url(p), p["source"]
        head = f"https://raw.githubusercontent.com/{src['repo']}/{src['commit']}/"
        assert url.startswith(head) and " " not in url, p["file_name"]
        assert urllib.parse.unquote(url[len(head):]) == src["path"], p["file_name"]


def test_a_part_of_the_built_set_keeps_its_photos_and_labels(tmp_path):
    """--from DEV --only/--drop/--split-as: exactly the photos of the prefixes, their labels unchanged but
    the split, the photos' bytes beside them; the two halves of a prefix split make up the whole; bad
    choices are refused with the file or option named."""
    dev = tmp_path / "dev"
    script = [sys.executable, str(ROOT / "scripts" / "real_dev.py")]
    assert subprocess.run([*script, "--out", str(dev), "--no-fetch"], capture_output=True).returncode == 0
    whole = json.loads((dev / "annotations.json").read_text())
    r = subprocess.run([*script, "--from", str(dev), "--out", str(tmp_path / "a"), "--only", "a_",
                        "--split-as", "train"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    part = json.loads((tmp_path / "a" / "annotations.json").read_text())
    names = {im["file_name"] for im in part["images"]}
    assert names == {p["file_name"] for p in LABELS if p["committed"] and p["file_name"].startswith("a_")}
    n = len(part["annotations"])
    assert f"{len(names)} photos, {n} bicycles (train {n}, val 0)" in r.stdout
    by_id = {a["id"]: a for a in whole["annotations"]}
    for a in part["annotations"]:
        assert a["split"] == "train" and {**by_id[a["id"]], "split": "train"} == a
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (dev / n).read_bytes()
    rest = load_script("scripts/real_dev.py").subset(dev, tmp_path / "rest", [], ["a_"], None)
    assert {im["file_name"] for im in rest["images"]} | names == {im["file_name"] for im in whole["images"]}
    assert sorted(a["id"] for a in rest["annotations"] + part["annotations"]) == \
        sorted(a["id"] for a in whole["annotations"])
    assert load_dataset(str(tmp_path / "rest")).samples  # a dataset bike8d reads
    z = str(tmp_path / "z")
    for args, said in ((["--from", str(dev), "--out", z, "--only", "zz_"], "no photo starts"),
                       (["--from", str(tmp_path / "none"), "--out", z], "no annotations.json"),
                       (["--from", str(dev), "--out", str(dev)], "the same folder"),
                       (["--out", z, "--only", "a_"], "pass it as --from")):
        r = subprocess.run([*script, *args], capture_output=True, text=True)
        assert r.returncode != 0 and said in r.stderr, (args, r.stderr)


def test_benchmark_box_masks_embed_each_photo_once_and_cache_each_kind(bench, tmp_path):
    """With a box segmenter each photo is embedded once for both readings, each reading's mask prompted by
    its own boxes; the masks are cached one subfolder a kind and read back without the segmenter."""
    from types import SimpleNamespace

    class Seg:  # mask value: how many boxes prompted it
        path = str(tmp_path / "sam") + "/"

        def __init__(self):
            self.calls = []

        def masks(self, rgb, box_sets):
            self.calls.append([len(s) for s in box_sets])
            return [np.full(rgb.shape[:2], float(len(s)), np.float32) for s in box_sets]

        def suppress(self, rgb, m):
            return m

    photos = {1: SimpleNamespace(rgb=np.zeros((4, 6, 3), np.uint8)),
              2: SimpleNamespace(rgb=np.zeros((5, 5, 3), np.uint8))}
    anns = [{"image_id": 1}, {"image_id": 1}, {"image_id": 2}]
    boxes = {"cyclist": [[0, 0, 1, 1], [1, 1, 1, 1], [0, 0, 2, 2]], "bicycle": [[0, 0, 1, 1], None, None]}
    images = {1: {"file_name": "a.jpg"}, 2: {"file_name": "b.jpg"}}
    seg = Seg()
    out = bench.box_masked(seg, photos, anns, boxes, str(tmp_path / "masks"), images)
    assert seg.calls == [[2, 1], [1]]  # photo 1 once for both kinds; photo 2 read with the cyclist box only
    assert (out["cyclist"][1] == 2).all() and (out["bicycle"][1] == 1).all() and 2 not in out["bicycle"]
    assert (tmp_path / "masks" / "sam" / "cyclist" / "a.npy").is_file()
    again = Seg()
    cached = bench.box_masked(again, photos, anns, boxes, str(tmp_path / "masks"), images)
    assert again.calls == []
    for kind in out:
        for iid in out[kind]:
            np.testing.assert_array_equal(cached[kind][iid], out[kind][iid])
