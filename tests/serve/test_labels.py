"""Labels in DIR/annotations.json: a round trip through the API that the SPEC §5 parser and the training
loader read as they are, errors that name the field, stale revisions refused, and concurrent writers
(threads, through the store and through HTTP) that never lose a label."""

import json
import threading

import pytest

pytest.importorskip("fastapi", reason="bike8d serve needs the 'serve' extra: pip install -e '.[serve]'")
from fastapi.testclient import TestClient  # noqa: E402

from bike8d.data.coco import CATEGORY, load_dataset, parse_coco  # noqa: E402
from bike8d.data.loader import RealDataset, load_split  # noqa: E402
from bike8d.errors import Bike8dError  # noqa: E402
from bike8d.serve.app import create_app  # noqa: E402
from bike8d.serve.labels import LabelConflict, LabelStore  # noqa: E402
from tests.serve.conftest import write_photo  # noqa: E402


def keypoints(n_labelled: int, x0=20.0, occluded=()) -> list[list[float]]:
    """11 keypoints, the first n_labelled on a line (visible, or occluded for the indices in `occluded`)."""
    return [[x0 + 10 * i, 50.0 + i, 1 if i in occluded else 2] if i < n_labelled else [0, 0, 0]
            for i in range(11)]


@pytest.fixture
def client(tiny_predictor, photos):
    return TestClient(create_app(tiny_predictor, data=str(photos)))


def test_round_trip_read_by_the_parser_and_the_training_loader(client, photos):
    assert [im["file_name"] for im in client.get("/api/labels").json()["images"]] == ["a.jpg", "b.png"]
    rider = {"bbox_bicycle": [10, 40, 100, 60], "bbox": [10, 5, 100, 95],
             "keypoints": keypoints(11, occluded={6})}
    alone = {"bbox_bicycle": [120, 50, 30, 40], "keypoints": keypoints(3, x0=125)}
    r = client.put("/api/labels/a.jpg", json={"bicycles": [rider, alone]})
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["width"] == 160 and got["height"] == 120 and len(got["bicycles"]) == 2
    assert got["bicycles"][0]["bbox"] == [10, 5, 100, 95]
    assert got["bicycles"][0]["bbox_bicycle"] == [10, 40, 100, 60]
    assert got["bicycles"][1]["bbox"] == [120, 50, 30, 40]  # no rider: the cyclist box is the bicycle box
    assert got["bicycles"][1]["keypoints"][5] == [0, 0, 0]
    assert client.put("/api/labels/b.png", json={"bicycles": [alone]}).status_code == 200
    assert client.get("/api/labels/a.jpg").json() == got

    doc = json.loads((photos / "annotations.json").read_text())
    assert doc["categories"] == [CATEGORY]
    coco = parse_coco(doc, "annotations.json")
    assert [s.file_name for s in coco.samples] == ["a.jpg", "a.jpg", "b.png"]
    s = coco.samples[0]
    assert s.bbox.tolist() == [10, 5, 100, 95] and s.bbox_bicycle.tolist() == [10, 40, 100, 60]
    assert s.keypoints[6].tolist() == [80, 56, 1] and s.keypoints[10].tolist() == [120, 60, 2]
    ann = doc["annotations"][1]
    assert ann["num_keypoints"] == 3 and ann["area"] == 1200 and ann["iscrowd"] == 0
    assert ann["keypoints"][9:] == [0] * 24  # vis 0 stored as 0, 0, 0 (SPEC §5)
    assert {im["file_name"]: (im["width"], im["height"]) for im in doc["images"]} == \
        {"a.jpg": (160, 120), "b.png": (200, 100)}

    _, samples = load_split(str(photos), "train", synthetic=False)  # what bike8d train --real does
    ds = RealDataset(samples, str(photos), crop_size=32, image_size=32, flip_p=0.0)
    item = ds[0]
    assert item["crop"].shape == (3, 32, 32) and item["vis"].tolist() == [2] * 6 + [1] + [2] * 4
    # keypoint 0 at u = 20 in the crop of the cyclist box (square side 100 from u = 10): -1 + 2 * 10 / 100
    assert item["kp2d"][0, 0].item() == pytest.approx(-0.8)

    listing = {im["file_name"]: im for im in client.get("/api/labels").json()["images"]}
    assert listing["a.jpg"]["bicycles"] == 2 and listing["a.jpg"]["keypoints"] == 14

    assert client.put("/api/labels/b.png", json={"bicycles": []}).status_code == 200  # cleared
    doc = json.loads((photos / "annotations.json").read_text())
    assert [im["file_name"] for im in doc["images"]] == ["a.jpg"] and len(doc["annotations"]) == 2
    assert not [p.name for p in photos.iterdir() if p.name.startswith(".tmp")]


def test_bad_labels_name_the_field(client, photos):
    cases = [
        ({"bbox_bicycle": [10, 10, 20, 20], "keypoints": keypoints(11)[:10]}, "expected 11 [u, v, vis]"),
        ({"keypoints": keypoints(2)}, "a box is needed"),
        ({"bbox_bicycle": [10, 10, 0, 20], "keypoints": keypoints(2)},
         "bicycles[0].bbox_bicycle: width and height"),
        ({"bbox_bicycle": [10, 10, 20, 20], "keypoints": [[1, 2, 3]] + keypoints(0)[1:]},
         "keypoints[0] (left_handle): visibility must be 0"),
        ({"bbox_bicycle": [10, 10, 20, 20], "keypoints": keypoints(3)[:3] + [[170, 5, 2]] + keypoints(0)[4:]},
         "keypoints[3] (steering_axis_1): (170, 5) is outside the 160 x 120 image"),
        ({"bbox_bicycle": [200, 10, 20, 20], "keypoints": keypoints(1)}, "lies outside the 160 x 120 image"),
    ]
    for bicycle, words in cases:
        r = client.put("/api/labels/a.jpg", json={"bicycles": [bicycle]})
        assert r.status_code == 422 and words in r.json()["detail"], (words, r.text)
        assert r.json()["detail"].startswith("a.jpg: bicycles[0]")
    assert not (photos / "annotations.json").exists()  # nothing half-saved


def test_a_stale_revision_is_refused(client):
    first = client.get("/api/labels/a.jpg").json()["revision"]
    one = {"bbox_bicycle": [10, 10, 50, 50], "keypoints": keypoints(2)}
    r = client.put("/api/labels/a.jpg", json={"bicycles": [one], "revision": first})  # tab 1
    assert r.status_code == 200
    r2 = client.put("/api/labels/a.jpg", json={"bicycles": [], "revision": first})  # tab 2, opened before
    assert r2.status_code == 409 and "changed elsewhere" in r2.json()["detail"]
    assert len(client.get("/api/labels/a.jpg").json()["bicycles"]) == 1  # tab 1's label kept
    r3 = client.put("/api/labels/a.jpg", json={"bicycles": [one, one], "revision": r.json()["revision"]})
    assert r3.status_code == 200


def test_existing_entries_are_kept(tiny_predictor, photos):
    write_photo(photos / "c.jpg", seed=3)
    other = {"id": 7, "image_id": 3, "category_id": 1, "bbox": [1, 1, 9, 9], "area": 81, "iscrowd": 0,
             "num_keypoints": 0, "keypoints": [0] * 33}
    doc = {"images": [{"id": 3, "file_name": "c.jpg", "width": 160, "height": 120,
                       "camera": {"K": [[900, 0, 80], [0, 900, 60], [0, 0, 1]]}}],
           "annotations": [other], "categories": [CATEGORY]}
    (photos / "annotations.json").write_text(json.dumps(doc))
    c = TestClient(create_app(tiny_predictor, data=str(photos)))
    assert c.put("/api/labels/a.jpg", json={"bicycles": [{"bbox_bicycle": [5, 5, 9, 9],
                                                          "keypoints": keypoints(1)}]}).status_code == 200
    c.put("/api/labels/c.jpg", json={"bicycles": []})  # the camera keeps c.jpg's image entry
    ds = load_dataset(str(photos))
    new = json.loads((photos / "annotations.json").read_text())
    assert new["images"][0]["camera"] == doc["images"][0]["camera"]
    assert [im["id"] for im in new["images"]] == [3, 4] and [a["id"] for a in new["annotations"]] == [8]
    assert len(ds.samples) == 1


def test_an_unreadable_annotations_file_stops_the_start(tiny_predictor, photos):
    (photos / "annotations.json").write_text('{"images": [')
    with pytest.raises(Bike8dError, match="annotations.json: not valid JSON .*fix or move it"):
        create_app(tiny_predictor, data=str(photos))
    (photos / "annotations.json").write_text('{"images": [], "annotations": [{"id": 1}], "categories": []}')
    with pytest.raises(Bike8dError, match=r"annotations.json: annotations\[0\]: missing field 'image_id'"):
        LabelStore(photos)


def test_two_writers_never_lose_a_label(photos):
    """Two threads save N labels each into the same file (different images, then the same image with
    revisions): every label is there at the end, the file parses, no temporary file is left."""
    store = LabelStore(photos)
    n = 15
    errors = []

    def writer(name: str, x0: float):
        try:
            for i in range(n):
                bicycles = [{"bbox_bicycle": [x0, 10, 20 + j, 20], "keypoints": keypoints(1, x0=x0)}
                            for j in range(i + 1)]
                store.save(name, bicycles)
        except Exception as e:  # noqa: BLE001  (reported below)
            errors.append(e)

    threads = [threading.Thread(target=writer, args=a) for a in (("a.jpg", 10.0), ("b.png", 30.0))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    coco = load_dataset(str(photos))
    assert [s.file_name.rsplit("/", 1)[-1] for s in coco.samples].count("a.jpg") == n
    assert [s.file_name.rsplit("/", 1)[-1] for s in coco.samples].count("b.png") == n
    assert len({s.annotation_id for s in coco.samples}) == 2 * n

    # the same image: each writer adds one bicycle at a time from the revision it read, retrying on conflict
    store.save("a.jpg", [])
    added = {"count": 0}

    def adder(x0: float):
        for _ in range(n):
            while True:
                cur = store.get("a.jpg")
                new = cur["bicycles"] + [{"bbox_bicycle": [x0, 10, 20, 20], "keypoints": keypoints(2, x0=x0)}]
                try:
                    store.save("a.jpg", new, cur["revision"])
                    added["count"] += 1
                    break
                except LabelConflict:
                    continue

    threads = [threading.Thread(target=adder, args=(x,)) for x in (10.0, 50.0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    boxes = [b["bbox_bicycle"][0] for b in store.get("a.jpg")["bicycles"]]
    assert added["count"] == 2 * n and sorted(boxes) == [10.0] * n + [50.0] * n
    assert not [p.name for p in photos.iterdir() if p.name.startswith(".tmp")]


def test_two_http_clients_at_once(tiny_predictor, photos):
    app = create_app(tiny_predictor, data=str(photos))
    statuses = []

    def tab(name: str):
        with TestClient(app) as c:
            for i in range(10):
                r = c.put(f"/api/labels/{name}", json={"bicycles": [
                    {"bbox_bicycle": [10, 10, 20 + i, 20], "keypoints": keypoints(i + 1)}]})
                statuses.append(r.status_code)

    threads = [threading.Thread(target=tab, args=(n,)) for n in ("a.jpg", "b.png")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert statuses == [200] * 20
    got = {s.file_name.rsplit("/", 1)[-1]: s for s in load_dataset(str(photos)).samples}
    assert set(got) == {"a.jpg", "b.png"}
    assert all(s.bbox[2] == 29 and (s.keypoints[:, 2] > 0).sum() == 10 for s in got.values())
