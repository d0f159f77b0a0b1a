"""Reading photos as users have them, and the camera each one implies."""

import io
import math

import numpy as np
import pytest
from PIL import Image

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.photos import images as im


def _photo(tmp_path, name="p.png", mode="RGB", size=(40, 30), **save):
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    img = Image.fromarray(a)
    if mode != "RGB":
        img = img.convert(mode)
    path = tmp_path / name
    img.save(path, **save)
    return path, a


@pytest.mark.parametrize(
    "mode,name",
    [
        ("L", "g.png"),
        ("P", "p.png"),
        ("CMYK", "c.jpg"),
        ("RGBA", "a.png"),
        ("LA", "la.png"),
        ("RGB", "w.webp"),
        ("RGB", "b.bmp"),
        ("RGB", "t.tiff"),
    ],
)
def test_any_mode_becomes_rgb8(tmp_path, mode, name):
    path, _ = _photo(tmp_path, name, mode)
    p = im.load_image(path)
    assert p.rgb.dtype == np.uint8 and p.rgb.shape == (30, 40, 3)


def test_16_bit_grey_is_scaled_not_clipped(tmp_path):
    a = np.full((10, 12), 65535, np.uint16)
    a[:, :6] = 32768
    Image.fromarray(a).save(tmp_path / "g16.png")
    p = im.load_image(tmp_path / "g16.png")
    assert p.rgb[0, 0, 0] == 128 and p.rgb[0, -1, 0] == 255  # not all 255 (clipped) nor all ~0


def test_transparent_parts_become_white(tmp_path):
    a = np.zeros((8, 8, 4), np.uint8)
    a[:4] = (200, 10, 10, 255)
    Image.fromarray(a, "RGBA").save(tmp_path / "t.png")
    p = im.load_image(tmp_path / "t.png")
    assert tuple(p.rgb[0, 0]) == (200, 10, 10) and tuple(p.rgb[-1, -1]) == (255, 255, 255)


def test_exif_orientation_applied_first_and_focal_read(tmp_path):
    a = np.zeros((30, 40, 3), np.uint8)
    a[0, 0] = 255  # top-left marker
    img = Image.fromarray(a)
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise for display
    exif.get_ifd(im.EXIF_IFD)[im.EXIF_FOCAL_35MM] = 28
    img.save(tmp_path / "r.jpg", exif=exif, quality=100)
    p = im.load_image(tmp_path / "r.jpg")
    assert p.rgb.shape == (40, 30, 3)  # portrait after rotation
    assert p.rgb[0, -1].mean() > 200  # the marker moved to the top-right
    assert p.focal_35mm == 28
    K, source = im.camera_for(p)
    assert source == "exif"
    # 28 mm on the 43.27 mm diagonal of full frame = the same angle of view on the photo's diagonal
    assert K[0, 0] == pytest.approx(28 * math.hypot(30, 40) / math.hypot(36, 24))
    assert (K[0, 2], K[1, 2]) == (15, 20)


def test_camera_order_intrinsics_fov_default(tmp_path):
    path, _ = _photo(tmp_path, "x.png", size=(200, 100))
    p = im.load_image(path)
    K, s = im.camera_for(p, K=im.parse_intrinsics("500,510,99,49"))
    assert s == "intrinsics" and K[1, 1] == 510 and K[0, 2] == 99
    K, s = im.camera_for(p, fov=90.0)
    assert s == "fov" and K[0, 0] == pytest.approx(100.0)  # half width / tan 45
    K, s = im.camera_for(p)
    assert s == "default" and np.allclose(K, Camera.default(200, 100).K)
    K, s = im.camera_for(p, default_fov=90.0)  # a fit profile's field of view: after everything else
    assert s == "profile" and K[0, 0] == K[1, 1] == pytest.approx(100.0)
    assert im.camera_for(p, fov=60.0, default_fov=90.0)[1] == "fov"


@pytest.mark.parametrize("text", ["1,2,3", "a,b,c,d", "0,1,1,1", "nan,1,1,1"])
def test_bad_intrinsics(text):
    with pytest.raises(Bike8dError, match="--intrinsics"):
        im.parse_intrinsics(text)


def test_bad_fov():
    with pytest.raises(Bike8dError, match="--fov"):
        im.fov_intrinsics(0.0, 10, 10)


def test_unreadable_files_name_the_file(tmp_path):
    (tmp_path / "text.jpg").write_text("not an image")
    with pytest.raises(Bike8dError, match="text.jpg: not an image"):
        im.load_image(tmp_path / "text.jpg")
    path, _ = _photo(tmp_path, "full.jpg", size=(200, 200), quality=95)
    data = path.read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(Bike8dError, match="cut.jpg: unreadable"):
        im.load_image(tmp_path / "cut.jpg")
    with pytest.raises(Bike8dError, match="nowhere.png: no such file"):
        im.load_image(tmp_path / "nowhere.png")


def test_zero_size_image_refused(tmp_path):
    buf = io.BytesIO()
    Image.new("RGB", (4, 4)).save(buf, "BMP")
    b = bytearray(buf.getvalue())
    b[18:22] = (0).to_bytes(4, "little")  # BMP width field -> 0
    (tmp_path / "z.bmp").write_bytes(bytes(b))
    with pytest.raises(Bike8dError, match="z.bmp"):
        im.load_image(tmp_path / "z.bmp")


def test_list_images(tmp_path):
    for n in ("b.jpg", "a.PNG", "notes.txt"):
        (tmp_path / n).write_bytes(b"")
    assert [p.split("/")[-1] for p in im.list_images([tmp_path])] == ["a.PNG", "b.jpg"]
    with pytest.raises(Bike8dError, match="no such file or folder"):
        im.list_images([tmp_path / "missing"])
