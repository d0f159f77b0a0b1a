"""End to end in a real browser: headless Chromium (Debian's `chromium`, driven by Playwright) opens
the Try page, uploads a photo, draws a box and waits for the picture and the numbers; then labels ten
photos on the Label page (boxes by dragging, keypoints by clicking, occluded with shift, undo, zoom,
next photo by key) and the saved annotations.json is checked against what was clicked, read by the
SPEC §5 parser and used for one real-data training step.

Skipped, saying what is missing, without Playwright or a Chromium binary (scripts/setup.sh installs
both). Playwright's own browser download is not needed: it drives the system's Chromium."""

import copy
import json
import shutil

import pytest
import torch

pytest.importorskip("fastapi", reason="bike8d serve needs the 'serve' extra: pip install -e '.[serve]'")
from bike8d.data.coco import parse_coco  # noqa: E402
from bike8d.data.loader import RealDataset, load_split  # noqa: E402
from bike8d.serve.app import create_app  # noqa: E402
from bike8d.serve.server import background  # noqa: E402
from bike8d.train import Config, collate, real_step  # noqa: E402
from tests.serve.conftest import write_photo  # noqa: E402

CHROMIUM_NAMES = ("chromium", "chromium-browser")
TIMEOUT_MS = 30_000
N_PHOTOS = 10


def chromium_or_skip() -> str:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("BROWSER TEST SKIPPED: the Python package 'playwright' is missing "
                    "(pip install -e '.[browser]'; scripts/setup.sh installs it)")
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("BROWSER TEST SKIPPED: no Chromium binary ('chromium' or 'chromium-browser' on PATH): "
                "apt-get install chromium (scripts/setup.sh installs it when run as root)")


@pytest.fixture
def browser():
    executable = chromium_or_skip()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=executable, headless=True, args=["--no-sandbox"])
        yield b
        b.close()


def to_client(page, u, v):
    return page.evaluate("([u, v]) => window.bike8d.view.toClient(u, v)", [u, v])


def drag(page, a, b):
    page.mouse.move(*to_client(page, *a))
    page.mouse.down()
    page.mouse.move(*to_client(page, *b), steps=4)
    page.mouse.up()


def click(page, u, v, shift=False):
    if shift:
        page.keyboard.down("Shift")
    page.mouse.click(*to_client(page, u, v))
    if shift:
        page.keyboard.up("Shift")


def saves(page) -> int:
    return int(page.evaluate("Number(document.body.dataset.saved || 0)"))


def wait_saves(page, n: int) -> None:
    page.wait_for_function(f"Number(document.body.dataset.saved || 0) >= {n}", timeout=TIMEOUT_MS)


def test_try_then_label_ten_photos(browser, tiny_predictor, tmp_path):
    photo = tmp_path / "mine.jpg"
    write_photo(photo, (320, 240), seed=5)
    data = tmp_path / "to_label"
    data.mkdir()
    for i in range(N_PHOTOS):
        write_photo(data / f"p{i:02d}.jpg", (160 + 8 * i, 120), seed=10 + i)
    app = create_app(tiny_predictor, data=str(data))
    with background(app) as url:
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        # --- Try: upload, draw a box, wait for the overlay and the numbers
        page.goto(url + "/")
        page.set_input_files("#file", str(photo))
        page.wait_for_function("window.bike8d.view.image !== null", timeout=TIMEOUT_MS)
        drag(page, (40, 30), (260, 200))
        page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
        assert page.evaluate("document.getElementById('picture').naturalWidth") == 320 + 240
        assert page.locator("#numbers tr").count() == 10  # heading, 8 parameters, box
        bbox = page.evaluate("window.bike8d.state.preds[0].bbox")
        assert bbox == pytest.approx([40, 30, 220, 170], abs=0.6)
        assert "camera from profile" in page.inner_text("#result-info")
        assert page.is_enabled("#download")

        # --- Label: ten photos
        page.goto(url + "/label")
        expected = {}
        for i in range(N_PHOTOS):
            name = f"p{i:02d}.jpg"
            page.wait_for_selector(f"body[data-image='{name}']", timeout=TIMEOUT_MS)
            assert page.evaluate("window.bike8d.view.image.naturalWidth") == 160 + 8 * i
            n = saves(page)
            drag(page, (20 + i, 20), (140, 100))  # the bicycle box (the first mode on a new photo)
            wait_saves(page, n + 1)
            if i == 0:
                page.keyboard.press("+")  # zoom: clicks must still land on the same image pixels
            click(page, 30.5 + i, 30)  # keypoint 0 visible
            click(page, 50, 40.5, shift=True)  # keypoint 1 occluded
            click(page, 70, 50)  # keypoint 2 ...
            wait_saves(page, n + 4)
            page.keyboard.press("z")  # ... undone
            wait_saves(page, n + 5)
            kps = [[30.5 + i, 30, 2], [50, 40.5, 1]] + [[0, 0, 0]] * 9
            box = [20 + i, 20, 120 - i, 80]
            cyclist = box
            if i % 3 == 0:  # a rider: the cyclist box too
                page.keyboard.press("c")
                drag(page, (10, 5), (150, 110))
                wait_saves(page, n + 6)
                cyclist = [10, 5, 140, 105]
            expected[name] = (box, cyclist, kps)
            page.keyboard.press("n")
        done = f"window.bike8d.state.images.filter(im => im.keypoints > 0).length === {N_PHOTOS}"
        page.wait_for_function(done, timeout=TIMEOUT_MS)
        assert not errors, errors

    doc = json.loads((data / "annotations.json").read_text())
    coco = parse_coco(doc, "annotations.json")
    got = {s.file_name: s for s in coco.samples}
    assert sorted(got) == sorted(expected)
    for name, (box, cyclist, kps) in expected.items():
        s = got[name]
        assert s.bbox_bicycle.tolist() == pytest.approx(box, abs=0.06), name
        assert s.bbox.tolist() == pytest.approx(cyclist, abs=0.06), name
        assert s.keypoints[:, 2].tolist() == [k[2] for k in kps], name
        uv = [t for k in kps for t in k[:2]]
        assert s.keypoints[:, :2].ravel().tolist() == pytest.approx(uv, abs=0.06), name

    # the labels train as they are: one real-data step of `bike8d train --real`
    _, samples = load_split(str(data), "train", synthetic=False)
    cfg_net = tiny_predictor.model.cfg
    ds = RealDataset(samples, str(data), cfg_net.crop_size, cfg_net.image_size)
    model = copy.deepcopy(tiny_predictor.model)
    before = [p.detach().clone() for p in model.real_parameters()]
    logs = real_step(model, torch.optim.Adam(model.parameters(), lr=1e-3), collate([ds[k] for k in range(4)]),
                     Config())
    assert logs and all(torch.isfinite(v) for v in logs.values())
    assert any(not torch.equal(a, b) for a, b in zip(before, model.real_parameters()))
