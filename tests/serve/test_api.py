"""The HTTP API with FastAPI's test client on a tiny random network: predictions in SPEC §6, the
errors a user meets (no box, a bad box, not an image, too big, a decompression bomb), file names that
never become paths, and one test with the shipped model on an example photo."""

import io
import json
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("fastapi", reason="bike8d serve needs the 'serve' extra: pip install -e '.[serve]'")
from fastapi.testclient import TestClient  # noqa: E402

from bike8d.serve.app import create_app, default_examples  # noqa: E402
from bike8d.serve.uploads import Limits, display_name  # noqa: E402

SPEC6 = {"image_id", "bbox", "pose8d", "keypoints_3d", "keypoints_2d", "heading"}
PARAMS = {"theta_p", "theta_s", "theta_x", "theta_y", "theta_z", "t_x", "t_y", "t_z"}


def png_bytes(size=(160, 120), seed=0) -> bytes:
    a = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, "PNG")
    return buf.getvalue()


def png_claiming(width: int, height: int) -> bytes:
    """A tiny PNG whose header claims width x height pixels (a decompression bomb's header)."""
    data = bytearray(png_bytes((8, 8)))
    ihdr = 8 + 4 + 4  # signature, chunk length, chunk type
    data[ihdr : ihdr + 8] = struct.pack(">II", width, height)
    crc = zlib.crc32(bytes(data[ihdr - 4 : ihdr + 13]))
    data[ihdr + 13 : ihdr + 17] = struct.pack(">I", crc)
    return bytes(data)


@pytest.fixture
def client(tiny_predictor, photos):
    return TestClient(create_app(tiny_predictor, data=str(photos), examples=default_examples()))


def post(client, url, data=None, image=None, name="photo.png", kind="image/png"):
    image = png_bytes() if image is None else image
    return client.post(url, files={"image": (name, image, kind)}, data=data or {})


def test_predict_with_a_box_answers_spec_predictions(client):
    r = post(client, "/api/predict", {"box": "10,20,100,80"})
    assert r.status_code == 200, r.text
    preds = r.json()
    assert isinstance(preds, list) and len(preds) == 1
    p = preds[0]
    assert SPEC6 <= set(p) and set(p["pose8d"]) == PARAMS
    assert p["bbox"] == [10, 20, 100, 80] and p["box_kind"] == "cyclist" and p["file_name"] == "photo.png"
    assert np.asarray(p["keypoints_3d"]).shape == (11, 3) and np.asarray(p["keypoints_2d"]).shape == (11, 2)
    assert np.isfinite(np.asarray(p["keypoints_3d"])).all()
    # the default profile (auto: photo for this fixed-camera model): square pixels of the SPEC field of view
    assert r.headers["X-Camera-Source"] == "profile" and r.headers["X-Image-Size"] == "160x120"


def test_camera_from_the_form(client):
    r = post(client, "/api/predict", {"box": "10,20,100,80", "fov": "90"})
    assert r.status_code == 200 and r.headers["X-Camera-Source"] == "fov"
    assert json.loads(r.headers["X-Camera-K"])[0][0] == pytest.approx(80.0)  # 160 / 2 / tan(45°)
    r = post(client, "/api/predict", {"box": "10,20,100,80", "intrinsics": "500,500,80,60"})
    assert r.status_code == 200 and r.headers["X-Camera-Source"] == "intrinsics"
    r = post(client, "/api/predict", {"box": "10,20,100,80", "intrinsics": "500,500,80,60", "fov": "60"})
    assert r.status_code == 422 and "one way" in r.json()["detail"]
    r = post(client, "/api/predict", {"box": "10,20,100,80", "intrinsics": "500,500"})
    assert r.status_code == 422 and r.json()["detail"].startswith("intrinsics: expected FX,FY,CX,CY")


def test_picture_is_a_png(client):
    r = post(client, "/api/picture", {"box": "10,20,100,80"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    im = Image.open(io.BytesIO(r.content))
    assert im.size == (160 + 120, 120)  # the photo and the square bird's-eye panel beside it


def test_missing_or_bad_box(client):
    r = post(client, "/api/predict")
    assert r.status_code == 422 and "a box is needed" in r.json()["detail"]
    assert "--detector" in r.json()["detail"]
    bad = [("1,2,3", "expected X,Y,W,H"), ("10,10,0,5", "zero area"), ("500,10,20,20", "outside")]
    for box, words in bad:
        r = post(client, "/api/predict", {"box": box})
        assert r.status_code == 422 and words in r.json()["detail"], r.text
        assert r.json()["detail"].startswith("box")


def test_only_images(client):
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, b"#!/bin/sh\necho hi\n", "x.sh", "text/x-sh")
    assert r.status_code == 415 and "not an image" in r.json()["detail"]
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, b"<html>hello</html>", "x.png", "image/png")
    assert r.status_code == 415 and "not an image" in r.json()["detail"]
    gif = io.BytesIO()
    Image.new("RGB", (20, 20)).save(gif, "GIF")
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, gif.getvalue(), "x.gif", "image/gif")
    assert r.status_code == 415 and "GIF is not accepted" in r.json()["detail"]
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, png_bytes()[:60], "cut.png", "image/png")
    assert r.status_code == 422 and "cut.png" in r.json()["detail"]  # truncated


def test_too_many_bytes_or_pixels(tiny_predictor):
    small = TestClient(create_app(tiny_predictor, limits=Limits(max_bytes=20_000, max_pixels=10_000)))
    big = png_bytes((200, 200))  # ~120 kB of noise: over the request limit
    r = post(small, "/api/predict", {"box": "1,1,5,5"}, big)
    assert r.status_code == 413 and "over the limit" in r.json()["detail"]  # the request
    r = post(small, "/api/predict", {"box": "1,1,5,5"}, png_bytes((100, 100)))  # ~30 kB
    assert r.status_code == 413 and "bytes is more than the limit of 20000" in r.json()["detail"]  # the file
    flat = io.BytesIO()
    Image.new("RGB", (120, 100)).save(flat, "PNG")  # 12,000 pixels in a few hundred bytes
    r = post(small, "/api/predict", {"box": "1,1,5,5"}, flat.getvalue())
    assert r.status_code == 413 and "120 x 100 = 12000 pixels" in r.json()["detail"]
    r = small.post("/api/predict", content=iter([b"--x\r\n"]),
                   headers={"Content-Type": "multipart/form-data"})
    assert r.status_code == 411  # streamed without Content-Length: refused before reading


def test_decompression_bomb_refused_before_decoding(client):
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, png_claiming(100_000, 100_000), "bomb.png")
    assert r.status_code == 413 and "decompression bomb" in r.json()["detail"], r.text
    r = post(client, "/api/predict", {"box": "1,1,5,5"}, png_claiming(9000, 9000), "big.png")
    assert r.status_code == 413 and "9000 x 9000 = 81000000 pixels" in r.json()["detail"], r.text


def test_client_file_names_never_become_paths(client, photos):
    r = post(client, "/api/predict", {"box": "10,20,100,80"}, name="../../evil/../x.png")
    assert r.status_code == 200 and r.json()[0]["file_name"] == "x.png"
    assert display_name("..") == "upload" and display_name("C:\\a\\b.jpg") == "b.jpg"
    secret = photos.parent / "secret.jpg"
    before = secret.read_bytes()
    names = ["../secret.jpg", "..%2Fsecret.jpg", "%2E%2E%2Fsecret.jpg", "..\\secret.jpg", str(secret),
             "%2F" + str(secret)[1:], "notes.txt", "missing.jpg"]
    for name in names:
        for url in [f"/api/labels/{name}", f"/api/images/{name}", f"/api/suggest/{name}?box=1,1,5,5"]:
            r = client.get(url)
            assert r.status_code == 404, (url, r.status_code)
        r = client.put(f"/api/labels/{name}", json={"bicycles": []})
        assert r.status_code == 404, (name, r.status_code)
    r = client.put("/api/labels/notes.txt", json={"bicycles": []})
    assert "'notes.txt' is not an image of" in r.json()["detail"]
    assert secret.read_bytes() == before
    assert sorted(p.name for p in photos.parent.iterdir()) == ["photos", "secret.jpg"]
    assert not (photos / "annotations.json").exists()


def test_labels_file_naming_outside_images_is_not_followed(tiny_predictor, photos):
    doc = {"images": [{"id": 1, "file_name": "../secret.jpg", "width": 160, "height": 120}],
           "annotations": [], "categories": []}
    (photos / "annotations.json").write_text(json.dumps(doc))
    c = TestClient(create_app(tiny_predictor, data=str(photos)))
    assert [im["file_name"] for im in c.get("/api/labels").json()["images"]] == ["a.jpg", "b.png"]
    assert c.get("/api/images/../secret.jpg").status_code == 404


def test_examples(client):
    ex = client.get("/api/examples").json()
    assert {e["name"] for e in ex} >= {"dog.jpg", "road_rider.jpg"}
    dog = next(e for e in ex if e["name"] == "dog.jpg")
    assert dog["boxes"] == [[129, 140, 438, 281]]  # examples/detections.json
    assert client.get(dog["url"]).content[:2] == b"\xff\xd8"
    assert client.get("/api/examples/..%2FREADME.md").status_code == 404


def test_pages_and_docs(client):
    for url in ["/", "/label", "/static/try.js", "/static/label.js", "/static/common.js", "/docs"]:
        assert client.get(url).status_code == 200, url
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/api/predict", "/api/picture", "/api/labels", "/api/labels/{name}"} <= set(paths)
    info = client.get("/api/info").json()
    assert len(info["keypoints"]) == 11 and info["detector"] is False and info["labelling"]


def test_detector_boxes_when_no_box_is_given(tiny_predictor, tmp_path):
    pytest.importorskip("onnxruntime")
    from bike8d.photos.detector import OnnxDetector
    from tests.photos.test_detector import export, yolov8_rows

    # photo 128 x 64 -> input 64 letterboxed (scale 0.5, 16 px above): photo box (20, 10, 40, 30)
    rows = yolov8_rows([((20, 28.5, 20, 15), 1, 0.9)])
    c = TestClient(create_app(tiny_predictor, detector=OnnxDetector(export(tmp_path, rows.T[None], 64))))
    image = png_bytes((128, 64))
    r = post(c, "/api/detect", {"box_kind": "bicycle"}, image)
    assert r.status_code == 200 and len(r.json()) == 1
    assert r.json()[0]["bbox"] == pytest.approx([20, 10, 40, 30], abs=0.01)
    r = post(c, "/api/predict", {"box_kind": "bicycle"}, image)
    assert r.status_code == 200, r.text
    p = r.json()[0]
    assert p["bbox"] == pytest.approx([20, 10, 40, 30], abs=0.01) and p["score"] == pytest.approx(0.9)
    assert post(TestClient(create_app(tiny_predictor)), "/api/detect").status_code == 404


def test_shipped_model_on_an_example_photo():
    """The default model, loaded once, on examples/road_rider.jpg with its box: a sane pose (its speed is
    measured by benchmarks/infer_speed.py, not here)."""
    from bike8d.predictor import Predictor

    folder = default_examples()
    if folder is None:
        pytest.skip("no examples/ folder beside the package (not a source checkout)")
    c = TestClient(create_app(Predictor.from_pretrained(), examples=folder))
    box = next(e for e in c.get("/api/examples").json() if e["name"] == "road_rider.jpg")["boxes"][0]
    image = (folder / "road_rider.jpg").read_bytes()
    r = post(c, "/api/predict", {"box": ",".join(map(str, box))}, image, "road_rider.jpg", "image/jpeg")
    assert r.status_code == 200, r.text
    p = r.json()[0]
    depth = p["pose8d"]["t_z"] + 12  # the camera is at z = -12
    assert 1 < depth < 60 and -1 <= p["heading"][1] <= 1
    uv = np.asarray(p["keypoints_2d"])
    x, y, w, h = box
    inside = (uv[:, 0] > x - w / 2) & (uv[:, 0] < x + 1.5 * w) & (uv[:, 1] > y - h / 2) \
        & (uv[:, 1] < y + 1.5 * h)
    assert inside.mean() > 0.8  # the keypoints are about the box


def test_the_second_look_serves_cyclist_boxes_only():
    """bike8d serve --second-look: a cyclist box is read again from the bicycle's own box (its
    predictions carry bicycle_box), a bicycle box once, as `bike8d predict --second-look` does."""
    from bike8d.predictor import Predictor

    folder = default_examples()
    if folder is None:
        pytest.skip("no examples/ folder beside the package (not a source checkout)")
    c = TestClient(create_app(Predictor.from_pretrained(second_look=True), examples=folder))
    assert c.get("/api/info").json()["second_look"] is True
    box = next(e for e in c.get("/api/examples").json() if e["name"] == "road_rider.jpg")["boxes"][0]
    image = (folder / "road_rider.jpg").read_bytes()
    answers = {}
    for kind in ("cyclist", "bicycle"):
        r = post(c, "/api/predict", {"box": ",".join(map(str, box)), "box_kind": kind}, image,
                 "road_rider.jpg", "image/jpeg")
        assert r.status_code == 200, r.text
        answers[kind] = r.json()[0]
    assert "bicycle_box" in answers["cyclist"] and "bicycle_box" not in answers["bicycle"]
    x, y, w, h = answers["cyclist"]["bicycle_box"]
    assert w * h < box[2] * box[3] * 1.2  # the bicycle's own box, not a grown cyclist's


def test_the_photo_profile_fits_through_square_pixels_of_the_spec_field_of_view(tiny_predictor, photos):
    """create_app(profile="photo"): the profile's fit settings on the model, and a photo with no camera
    gets square pixels of the SPEC's field of view (X-Camera-Source "profile"), as `bike8d predict
    --fit-profile photo` gives it."""
    import copy

    from bike8d.errors import Bike8dError
    from bike8d.photos.profiles import PROFILES

    predictor = copy.deepcopy(tiny_predictor)
    client = TestClient(create_app(predictor, profile="photo"))
    assert client.get("/api/info").json()["fit_profile"] == "photo"
    for key, value in PROFILES["photo"].overrides.items():
        assert getattr(predictor.model.cfg, key) == value
    r = post(client, "/api/predict", {"box": "10,20,100,80"})
    assert r.status_code == 200 and r.headers["X-Camera-Source"] == "profile"
    K = json.loads(r.headers["X-Camera-K"])
    assert K[0][0] == pytest.approx(K[1][1]) == pytest.approx(160 / 512 * 800)  # the SPEC's 800 px at 512
    r = post(client, "/api/predict", {"box": "10,20,100,80", "fov": "90"})
    assert r.headers["X-Camera-Source"] == "fov"
    with pytest.raises(Bike8dError, match="unknown profile"):
        create_app(copy.deepcopy(tiny_predictor), profile="fast")


def test_a_rider_model_gives_every_box_its_cue(tiny_predictor, tmp_path):
    """create_app(rider=...): each prediction carries the rider model's cue, as `predict --rider-pose`."""
    import copy

    from bike8d.photos.rider import RiderPose
    from tests.photos.test_rider import body, movenet_like

    rider = RiderPose(movenet_like(tmp_path / "away.onnx", body(0.4, 0.6)))
    client = TestClient(create_app(copy.deepcopy(tiny_predictor), rider=rider))
    assert client.get("/api/info").json()["rider_pose"] == rider.path
    r = post(client, "/api/predict", {"box": "10,20,100,80"})
    assert r.status_code == 200 and r.json()[0]["rider_facing"] == -1
