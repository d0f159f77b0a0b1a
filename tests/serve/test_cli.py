"""`bike8d serve`: loopback by default, loud about any other address, the model loaded once."""

import pytest

pytest.importorskip("fastapi", reason="bike8d serve needs the 'serve' extra: pip install -e '.[serve]'")
import uvicorn  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from bike8d.cli import main  # noqa: E402
from bike8d.predictor import Predictor  # noqa: E402
from bike8d.serve import server  # noqa: E402
from tests.serve.test_api import png_bytes  # noqa: E402


@pytest.fixture
def fake_run(monkeypatch):
    calls = []
    monkeypatch.setattr(server, "build", lambda **kw: ("app", kw))
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append((app, kw)))
    return calls


def test_loopback_by_default(fake_run, capsys):
    assert main(["serve", "--data", "DIR", "--keypoint-model", "KP"]) == 0
    (app, kw), = fake_run
    assert kw["host"] == "127.0.0.1" and kw["port"] == 8000 and app[1]["data"] == "DIR"
    assert app[1]["keypoint_model"] == "KP" and app[1]["second_look"] is False
    err = capsys.readouterr()
    assert "NOT only on this machine" not in err.err and "http://127.0.0.1:8000/" in err.out


def test_any_other_host_is_said_loudly(fake_run, capsys):
    assert main(["serve", "--host", "0.0.0.0", "--port", "8123"]) == 0
    assert fake_run[0][1]["host"] == "0.0.0.0" and fake_run[0][1]["port"] == 8123
    err = capsys.readouterr().err
    assert "listening on 0.0.0.0, NOT only on this machine" in err and "!" * 100 in err


def test_the_second_look_reaches_the_app(fake_run):
    assert main(["serve", "--second-look"]) == 0
    assert fake_run[0][0][1]["second_look"] is True


def test_build_with_the_second_look(tiny_predictor):
    c = TestClient(server.build(model=tiny_predictor.meta["path"], second_look=True))
    assert c.get("/api/info").json()["second_look"] is True


def test_is_loopback():
    assert all(server.is_loopback(h) for h in ("127.0.0.1", "127.1.2.3", "::1", "localhost"))
    assert not any(server.is_loopback(h) for h in ("0.0.0.0", "::", "192.168.1.2", "example.com", ""))


def test_the_model_is_loaded_once(tiny_predictor, photos, monkeypatch):
    loads = []
    load = Predictor.from_checkpoint

    def counting(path, *a, **kw):
        loads.append(path)
        return load(path, *a, **kw)

    monkeypatch.setattr(Predictor, "from_checkpoint", counting)
    path = tiny_predictor.meta["path"]
    c = TestClient(server.build(model=path, data=str(photos)))
    for _ in range(3):
        r = c.post("/api/predict", files={"image": ("a.png", png_bytes(), "image/png")},
                   data={"box": "5,5,50,50"})
        assert r.status_code == 200
    assert c.get("/api/suggest/a.jpg?box=5,5,50,50").status_code == 200
    assert loads == [path]


def test_the_built_detector_serves_when_none_is_named(tiny_predictor, tmp_path, monkeypatch):
    import numpy as np

    from tests.photos.test_detector import export

    path = tiny_predictor.meta["path"]
    assert TestClient(server.build(model=path)).get("/api/info").json()["detector"] is False
    rows = np.array([[[10, 20, 50, 60, 0.8, 1]]], np.float32)  # a bicycle, input 64 px
    monkeypatch.setattr("bike8d.photos.detector.DEFAULT_DETECTOR", str(export(tmp_path, rows, 64)))
    c = TestClient(server.build(model=path))
    assert c.get("/api/info").json()["detector"] is True
    r = c.post("/api/detect", files={"image": ("a.png", png_bytes(), "image/png")},
               data={"box_kind": "bicycle"})
    # photo 160 x 120 -> scale 0.4, 8 px of padding above: photo (25, 30) to (125, 130), clipped at 120
    [box] = r.json()
    assert r.status_code == 200 and np.allclose(box["bbox"], [25, 30, 100, 90], atol=1e-3)
