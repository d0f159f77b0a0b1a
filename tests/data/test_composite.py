"""Compositing and the UV-rotation augmentation."""

import numpy as np
import pytest
from PIL import Image

from bike8d.data.composite import Backgrounds, alpha_blend, appearance_augment, rotate_uv


def _rgba(rng, h=32, w=40):
    rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    rgba[:, : w // 2, 3] = 0  # left half transparent
    rgba[:, w // 2:, 3] = 255
    rgba[0, -1, 3] = 128
    return rgba


def test_alpha_blend_keeps_background_where_transparent():
    rng = np.random.default_rng(0)
    fg, bg = _rgba(rng), rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
    out = alpha_blend(fg, bg)
    assert np.array_equal(out[:, :20], bg[:, :20]) and np.array_equal(out[1:, 20:], fg[1:, 20:, :3])
    expect = np.rint(fg[0, -1, :3].astype(float) * 128 / 255 + bg[0, -1].astype(float) * 127 / 255)
    assert np.abs(out[0, -1].astype(int) - expect).max() <= 1
    with pytest.raises(ValueError, match="background"):
        alpha_blend(fg, bg[:10])


def test_rotate_uv_zero_is_identity_and_keeps_luma():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    assert np.array_equal(rotate_uv(rgb, 0.0), rgb)
    grey = np.full((4, 4, 3), 120, np.uint8)  # no chroma: any rotation leaves it
    assert np.array_equal(rotate_uv(grey, 27.0), grey)
    mid = rng.integers(90, 160, (16, 16, 3), dtype=np.uint8)  # unclipped: +a then -a returns
    assert np.abs(rotate_uv(rotate_uv(mid, 25.0), -25.0).astype(int) - mid).max() <= 1
    red = np.array([[[200, 30, 30]]], np.uint8)
    assert rotate_uv(red, 30.0)[0, 0].tolist() != red[0, 0].tolist()
    y = lambda c: c.astype(float) @ [0.299, 0.587, 0.114]
    assert abs(y(rotate_uv(mid, 20.0)) - y(mid)).max() <= 1.0


def test_appearance_augment_touches_foreground_only():
    rng = np.random.default_rng(2)
    rgba = _rgba(rng)
    out = appearance_augment(rgba, np.random.default_rng(5), p=1.0)
    assert np.array_equal(out[..., 3], rgba[..., 3]) and np.array_equal(out[:, :20], rgba[:, :20])
    assert not np.array_equal(out[:, 20:, :3], rgba[:, 20:, :3])
    assert appearance_augment(rgba, np.random.default_rng(5), p=0.0) is rgba
    hits = sum(appearance_augment(rgba, np.random.default_rng(s)) is not rgba for s in range(400))
    assert 60 < hits < 140  # p = 0.25


def test_procedural_and_photo_backgrounds(tmp_path):
    bgs = Backgrounds()
    a = bgs.sample(np.random.default_rng(3), 64, 48)
    assert a.shape == (48, 64, 3) and a.dtype == np.uint8 and a.std() > 1
    assert np.array_equal(a, bgs.sample(np.random.default_rng(3), 64, 48))
    kinds = {bgs.sample(np.random.default_rng(s), 32, 32).tobytes() for s in range(6)}
    assert len(kinds) == 6
    Image.fromarray(np.full((20, 30, 3), 77, np.uint8)).save(tmp_path / "p.png")
    photo = Backgrounds(str(tmp_path)).sample(np.random.default_rng(0), 64, 64)  # upscaled, cropped
    assert photo.shape == (64, 64, 3) and (photo == 77).all()
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match="no images"):
        (tmp_path / "empty").mkdir()
        Backgrounds(str(tmp_path / "empty"))


def test_photo_fraction_mixes_photos_and_procedural_scenes(tmp_path):
    Image.fromarray(np.full((20, 30, 3), 77, np.uint8)).save(tmp_path / "p.png")
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match="train.background_photos"):
        Backgrounds(str(tmp_path), photo_fraction=1.5)
    half = Backgrounds(str(tmp_path), photo_fraction=0.5)
    is_photo = [(half.sample(np.random.default_rng(s), 16, 16) == 77).all() for s in range(40)]
    assert 8 < sum(is_photo) < 32  # both kinds
    none = Backgrounds(str(tmp_path), photo_fraction=0.0)
    assert not any((none.sample(np.random.default_rng(s), 16, 16) == 77).all() for s in range(10))
