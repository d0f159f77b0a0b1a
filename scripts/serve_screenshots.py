"""Screenshots of the two pages of `bike8d serve` for docs/ (docs/serve-try.png, docs/serve-label.png).

The shipped model and examples/road_rider.jpg: the Try page with the example's box predicted, and the
Label page on a copy of the photo with the boxes drawn and the model's guess as the starting keypoints.
Headless Chromium (Debian's) driven by Playwright, as in tests/serve/test_browser.py.

    python scripts/serve_screenshots.py [--out docs]
"""

from __future__ import annotations

import argparse
import io
import shutil
import tempfile
from pathlib import Path

from PIL import Image

from bike8d.serve.app import create_app, default_examples
from bike8d.serve.server import background, load_predictor

PHOTO = "road_rider.jpg"
BICYCLE_BOX = (338, 250, 187, 142)  # the bicycle in examples/road_rider.jpg, drawn by eye
CYCLIST_BOX = (338, 146, 188, 248)  # its detections.json box
TIMEOUT_MS = 60_000


def save_small(png: bytes, path: Path) -> None:
    """Palette PNG (256 colours): a screenshot of a page with a photo in a few hundred kB."""
    im = Image.open(io.BytesIO(png)).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    im.save(path, optimize=True)
    print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")


def drag(page, box) -> None:
    x, y, w, h = box
    a = page.evaluate("([u, v]) => window.bike8d.view.toClient(u, v)", [x, y])
    b = page.evaluate("([u, v]) => window.bike8d.view.toClient(u, v)", [x + w, y + h])
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move(*b, steps=5)
    page.mouse.up()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    out = Path(args.out)
    examples = default_examples()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if examples is None or chromium is None:
        raise SystemExit("needs a source checkout (examples/) and Chromium (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as data:
        shutil.copy(examples / PHOTO, Path(data) / PHOTO)
        app = create_app(load_predictor(), data=data, examples=examples)
        with background(app) as url, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url + "/")
            page.wait_for_selector(f"#examples option[value='{PHOTO}']", state="attached", timeout=TIMEOUT_MS)
            page.select_option("#examples", PHOTO)  # one box in detections.json: predicted at once
            page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
            save_small(page.screenshot(full_page=True), out / "serve-try.png")

            page.goto(url + "/label")
            page.wait_for_selector(f"body[data-image='{PHOTO}']", timeout=TIMEOUT_MS)
            drag(page, BICYCLE_BOX)
            page.keyboard.press("c")
            drag(page, CYCLIST_BOX)
            page.wait_for_function("Number(document.body.dataset.saved || 0) >= 2", timeout=TIMEOUT_MS)
            page.keyboard.press("s")  # the model's guess as the starting point
            page.wait_for_function("Number(document.body.dataset.saved || 0) >= 3", timeout=TIMEOUT_MS)
            page.keyboard.press("k")
            save_small(page.screenshot(), out / "serve-label.png")
            browser.close()


if __name__ == "__main__":
    main()
