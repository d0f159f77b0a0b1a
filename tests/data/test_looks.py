"""Load-time sim-to-real levers (data.looks): identities at their neutral settings, what each changes
and what it must leave alone, and their use in the training dataset (seeded, off for validation)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from bike8d.data import looks
from bike8d.data.loader import RealDataset, SyntheticDataset, load_split
from bike8d.errors import Bike8dError
from bike8d.geometry.crop import warp_crop
from tests.model.toydata import make_real_set, make_synthetic_set


def _rgba(h=48, w=64):
    rng = np.random.default_rng(0)
    rgba = np.zeros((h, w, 4), np.uint8)
    rgba[..., :3] = rng.integers(0, 256, (h, w, 3))
    rgba[10:30, 20:40, 3] = 255
    return rgba


def test_probabilities_are_checked():
    with pytest.raises(ValueError, match="train.photo"):
        looks.Looks(photo=1.5)
    assert not looks.Looks().any and looks.Looks(clutter=0.1).any


def test_colour_jitter_identity_and_foreground_only():
    rgba = _rgba()
    np.testing.assert_array_equal(looks.colour_jitter(rgba, (1.0, 1.0, 1.0)), rgba)
    out = looks.colour_jitter(rgba, (1.3, 0.8, 0.0))
    fg = rgba[..., 3] > 0
    np.testing.assert_array_equal(out[~fg], rgba[~fg])  # transparent pixels untouched
    np.testing.assert_array_equal(out[..., 3], rgba[..., 3])
    grey = out[fg][:, :3].astype(int)
    assert np.abs(grey[:, 0] - grey[:, 1]).max() <= 1  # saturation 0: grey
    assert not np.array_equal(out[fg], rgba[fg])


def _neutral(**kw):
    base = dict(gain=np.ones(3), gamma=1.0, blur=0.0, motion=(0.0, 0.0), down=1.0, noise=0.0, vignette=0.0,
                jpeg=0, seed=0)
    return looks.PhotoLook(**{**base, **kw})


def test_photo_look_neutral_is_identity_and_each_part_acts():
    rgb = _rgba()[..., :3].copy()
    np.testing.assert_array_equal(_neutral().apply(rgb, 1.0), rgb)
    dark = _neutral(gain=np.full(3, 0.5)).apply(rgb, 1.0).astype(int)
    np.testing.assert_allclose(dark, np.rint(rgb * 0.5), atol=1)  # exposure is a gain
    blurred = _neutral(blur=2.0).apply(rgb, 1.0)
    assert blurred.astype(float).std() < rgb.astype(float).std() * 0.6  # noise image smoothed
    assert np.array_equal(_neutral(blur=2.0).apply(rgb, 0.1), rgb)  # sub-pixel at this input's scale
    jpeg = _neutral(jpeg=30).apply(rgb, 1.0)
    assert jpeg.shape == rgb.shape and not np.array_equal(jpeg, rgb)
    vig = _neutral(vignette=0.5).apply(np.full((40, 40, 3), 200, np.uint8), 1.0)
    assert vig[20, 20, 0] == 200 and vig[0, 0, 0] < 120  # corners darker, centre kept
    noisy = _neutral(noise=5.0, seed=3)
    np.testing.assert_array_equal(noisy.apply(rgb, 1.0), noisy.apply(rgb, 1.0))  # seeded
    for s in range(20):  # random draws keep shape and type
        out = looks.PhotoLook.draw(np.random.default_rng(s)).apply(rgb, 1.0)
        assert out.shape == rgb.shape and out.dtype == np.uint8


def test_mask_spoil_fills_wheels_and_greying_is_the_segmenters():
    alpha = np.zeros((100, 100), np.uint8)
    import cv2

    cv2.circle(alpha, (50, 50), 30, 255, 3)  # a wheel's rim: a ring
    clean = looks.MaskSpoil(fill=0.0, soft=0.0, holes=0, blobs=0, floor=0.0, seed=0).mask(alpha, 100)
    np.testing.assert_array_equal(clean, (alpha > 127).astype(np.float32))
    filled = looks.MaskSpoil(fill=0.7, soft=0.0, holes=0, blobs=0, floor=0.0, seed=0).mask(alpha, 100)
    assert clean[50, 50] == 0 and filled[50, 50] == 1  # spoked wheels come out filled
    small = looks.MaskSpoil(fill=0.3, soft=0.0, holes=0, blobs=0, floor=0.0, seed=0).mask(alpha, 100)
    assert small[50, 50] == 0  # a hole wider than the fill stays open
    floor = looks.MaskSpoil(fill=0.0, soft=0.0, holes=0, blobs=0, floor=0.2, seed=0).mask(alpha, 100)
    assert floor.min() == pytest.approx(0.2)
    rgb = np.full((100, 100, 3), 10, np.uint8)
    out = looks.grey_background(rgb, clean)
    assert tuple(out[0, 0]) == (looks.GREY,) * 3 and tuple(out[50, 20]) == (10, 10, 10)


def test_clutter_keeps_shapes_and_changes_pixels():
    rng = np.random.default_rng(0)
    under = np.full((40, 40, 3), 100, np.uint8)
    pasted = looks.paste(under, _rgba(), rng, scale=(1.0, 1.0), shift=0.0)
    assert pasted.shape == under.shape and (pasted != 100).any()
    occluded = looks.occlude(under, np.random.default_rng(1))
    assert occluded.shape == under.shape and (occluded != under).any()


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return make_synthetic_set(tmp_path_factory.mktemp("looks") / "synth", n=12)


def test_dataset_levers_are_seeded_and_off_for_validation(synth):
    _, s = load_split(synth, "train", synthetic=True)
    all_on = looks.Looks(colour=1.0, photo=1.0, clutter=1.0, mask_grey=1.0)
    plain = SyntheticDataset(s, synth, 40, 24, augment_p=0.0, cache=True)
    ds = SyntheticDataset(s, synth, 40, 24, augment_p=0.0, cache=True, looks=all_on)
    a, b = ds[(1, 7)], ds[(1, 7)]
    assert torch.equal(a["crop"], b["crop"]) and torch.equal(a["image"], b["image"])
    assert not torch.equal(a["crop"], plain[(1, 7)]["crop"])
    for k in ("kp2d", "vis", "pose", "box"):  # pixels only: targets as without the levers
        assert torch.equal(a[k], plain[(1, 7)][k])
    val = SyntheticDataset(s, synth, 40, 24, augment=False, looks=all_on)
    val_plain = SyntheticDataset(s, synth, 40, 24, augment=False)
    assert torch.equal(val[(1, 7)]["crop"], val_plain[(1, 7)]["crop"])


def test_real_items_take_the_box_kind(tmp_path):
    real = make_real_set(tmp_path / "real", n=4)
    _, s = load_split(real, None, synthetic=False)
    with pytest.raises(Bike8dError, match="train.box_kind"):
        RealDataset(s, real, 40, 24, box_kind="rider")
    for smp in s:  # give every sample a bicycle box inside its cyclist box
        x, y, w, h = smp.bbox
        smp.bbox_bicycle = np.array([x + 0.1 * w, y + 0.3 * h, 0.8 * w, 0.7 * h])
    cyc = RealDataset(s, real, 40, 24, flip_p=0.0)[(0, 0)]
    bic = RealDataset(s, real, 40, 24, flip_p=0.0, box_kind="bicycle")[(0, 0)]
    np.testing.assert_allclose(cyc["box"].numpy(), s[0].bbox, rtol=1e-6)
    np.testing.assert_allclose(bic["box"].numpy(), s[0].bbox_bicycle, rtol=1e-6)


def test_clean_items_have_every_lever_off(synth):
    """train.clean: a clean item has the exact cyclist box, no looks and a procedural background; the
    draw is its own stream, so clean = 0 leaves every item as it was; about `clean` of the items are."""
    _, s = load_split(synth, "train", synthetic=True)
    levers = dict(augment_p=1.0, augment_degrees=180.0, cache=True, box_kind="either", box_noise=1.0,
                  looks=looks.Looks(colour=1.0, photo=1.0, clutter=1.0, mask_grey=1.0))
    with pytest.raises(Bike8dError, match="train.clean"):
        SyntheticDataset(s, synth, 40, 24, clean=1.5, **levers)
    base = SyntheticDataset(s, synth, 40, 24, **levers)
    off = SyntheticDataset(s, synth, 40, 24, clean=0.0, **levers)
    on = SyntheticDataset(s, synth, 40, 24, clean=1.0, **levers)
    plain = SyntheticDataset(s, synth, 40, 24, augment_p=0.0, cache=True)
    for i, seed in ((0, 3), (1, 7), (2, 11)):
        assert torch.equal(off[(i, seed)]["crop"], base[(i, seed)]["crop"])  # clean = 0: bit-identical
        a, p = on[(i, seed)], plain[(i, seed)]
        np.testing.assert_allclose(a["box"].numpy(), s[i].bbox, rtol=1e-6)  # the exact cyclist box
        for k in ("kp2d", "vis", "pose"):
            assert torch.equal(a[k], p[k])
        assert not np.allclose(base[(i, seed)]["box"].numpy(), s[i].bbox)  # the levers jitter it
        # The foreground's pixels are the plain render's (the crop cut from the cached context, so
        # resampled once more: close, not equal), wherever the render is opaque.
        alpha = warp_crop(np.asarray(Image.open(s[i].file_name).convert("RGBA")), s[i].bbox, 40)[..., 3]
        fg = torch.from_numpy(alpha == 255)
        diff = (a["crop"].float() - p["crop"].float()).abs().permute(1, 2, 0)[fg]
        assert diff.mean() < 8
    part = SyntheticDataset(s, synth, 40, 24, clean=0.3, **levers)
    exact = [np.allclose(part[(0, seed)]["box"].numpy(), s[0].bbox, rtol=1e-6) for seed in range(200)]
    assert 0.2 < np.mean(exact) < 0.4


def test_clean_items_box_kind(synth):
    """train.clean_box: clean items take the exact box of that kind; "either" gives each kind about half
    the time; the default stays the cyclist box, and an unknown kind is refused by name."""
    _, s = load_split(synth, "train", synthetic=True)
    i = 0  # the toy frames have no rider: give the first a bicycle box inside its cyclist box
    x, y, w, h = s[i].bbox
    s[i].bbox_bicycle = np.array([x, y + 0.3 * h, w, 0.7 * h])
    with pytest.raises(Bike8dError, match="train.clean_box"):
        SyntheticDataset(s, synth, 40, 24, clean=1.0, clean_box="rider")
    bic = SyntheticDataset(s, synth, 40, 24, clean=1.0, clean_box="bicycle", augment_p=0.0, cache=True)
    np.testing.assert_allclose(bic[(i, 5)]["box"].numpy(), s[i].bbox_bicycle, rtol=1e-6)
    either = SyntheticDataset(s, synth, 40, 24, clean=1.0, clean_box="either", box_kind="either",
                              box_noise=1.0, augment_p=0.0, cache=True)
    kinds = []
    for seed in range(60):
        b = either[(i, seed)]["box"].numpy()
        exact_bicycle = np.allclose(b, s[i].bbox_bicycle, rtol=1e-6)
        assert exact_bicycle or np.allclose(b, s[i].bbox, rtol=1e-6)  # exact, never jittered
        kinds.append(exact_bicycle)
    assert 0.3 < np.mean(kinds) < 0.7


def test_clean_items_take_procedural_backgrounds(synth, tmp_path):
    """A clean item's background is a procedural scene even where every other background is a photo."""
    _, s = load_split(synth, "train", synthetic=True)
    (tmp_path / "bg").mkdir()
    Image.new("RGB", (64, 64), (255, 0, 0)).save(tmp_path / "bg" / "red.png")
    kw = dict(backgrounds=str(tmp_path / "bg"), background_photos=1.0, augment_p=0.0)

    def pixels(ds):
        return ds[(0, 3)]["image"].permute(1, 2, 0).reshape(-1, 3)

    photo = pixels(SyntheticDataset(s, synth, 40, 24, **kw))
    clean = pixels(SyntheticDataset(s, synth, 40, 24, clean=1.0, **kw))
    red = torch.tensor([255, 0, 0], dtype=photo.dtype)
    assert (photo == red).all(1).float().mean() > 0.5  # the photo behind most of the image
    assert (clean == red).all(1).float().mean() < 0.01
