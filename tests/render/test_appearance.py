"""Random appearance: materials redrawn within their kind, patterns drawn by the renderer, lights
re-exposed."""

import numpy as np
import pytest
import trimesh

from bike8d.assets.materials import CHROME, PATTERNS, TYRE_BLACK, Material
from bike8d.geometry.camera import Camera
from bike8d.render.appearance import (
    EXPOSURE_STOPS,
    WHITE_BALANCE,
    RandomLooks,
    random_lighting,
    random_material,
)
from bike8d.render.lighting import Lighting
from bike8d.render.renderer import DrawItem, Renderer

PAINT = Material("paint", (0.8, 0.1, 0.1), metallic=0.1, roughness=0.3)


def test_materials_redrawn_within_their_kind():
    rng = np.random.default_rng(0)
    paints = [random_material(PAINT, rng) for _ in range(300)]
    tyres = [random_material(TYRE_BLACK, rng) for _ in range(300)]
    metals = [random_material(CHROME, rng) for _ in range(100)]
    assert all(m.name == "paint" for m in paints)
    hues = np.array([m.color for m in paints])
    assert hues.std(0).min() > 0.2  # any colour
    assert {m.pattern for m in paints} == set(range(len(PATTERNS)))  # plain and every pattern
    patterned = np.mean([m.pattern > 0 for m in paints])
    assert 0.25 < patterned < 0.45
    assert min(m.metallic for m in paints) == 0.0 and max(m.metallic for m in paints) > 0.6  # matte .. metal
    assert all(m.pattern == 0 and m.metallic == 0.0 for m in tyres)
    dark = np.mean([max(m.color) <= 0.15 for m in tyres])
    assert 0.6 < dark < 0.8  # most tyres black
    assert all(m.metallic >= 0.6 and m.pattern == 0 for m in metals)


def test_human_looks_keep_skin_and_hair_tones_and_redraw_the_rest():
    skin = Material("skin", (0.87, 0.68, 0.55), metallic=0.0, roughness=0.7)
    hair = Material("hair", (0.25, 0.16, 0.08), metallic=0.0, roughness=0.9)
    rng = np.random.default_rng(2)
    for base in (skin, hair):
        kept = [random_material(base, rng, human=True) for _ in range(200)]
        ratios = np.array([np.asarray(m.color) / np.asarray(base.color) for m in kept])  # (200, 3)
        assert np.allclose(ratios, ratios[:, :1], atol=2e-3)  # one tone, brighter or darker (clipped at 1)
        assert 0.5 - 1e-9 <= ratios.min() and ratios.max() <= 1.15 + 1e-9
        assert all(m.pattern == 0 and m.metallic == 0.0 for m in kept)
    wild = [random_material(skin, rng) for _ in range(200)]  # without: skin any colour half the time
    off = [np.ptp(np.asarray(m.color) / np.asarray(skin.color)) > 0.05 for m in wild]
    assert 0.35 < np.mean(off) < 0.65
    assert np.array([random_material(PAINT, rng, human=True).color for _ in range(100)]).std(0).min() > 0.2


def test_random_looks_keep_shared_materials_shared_and_are_seeded():
    looks = RandomLooks(np.random.default_rng(4))
    first = looks(PAINT)
    assert looks(PAINT) is first and looks(CHROME) != first
    again = RandomLooks(np.random.default_rng(4))
    assert again(PAINT) == first


def test_lighting_exposure_and_white_balance():
    base = Lighting()
    rng = np.random.default_rng(1)
    for _ in range(50):
        lit = random_lighting(base, rng)
        assert lit.key_dir == base.key_dir and lit.fill_dir == base.fill_dir
        gain = np.asarray(lit.key_color) / np.asarray(base.key_color)  # (r, g, b) gains
        assert 2 ** EXPOSURE_STOPS[0] - 1e-9 <= gain[1] <= 2 ** EXPOSURE_STOPS[1] + 1e-9
        t = gain[0] / gain[1] - 1
        assert abs(t) <= WHITE_BALANCE + 1e-9 and np.isclose(gain[2] / gain[1], 1 - t)
        np.testing.assert_allclose(np.asarray(lit.sky_color) / np.asarray(base.sky_color), gain)


@pytest.mark.parametrize("pattern", [1, 2, 3])
def test_renderer_draws_patterns_of_two_colours(pattern):
    r = Renderer(Camera.default(96), samples=1)
    cam = r.camera
    corners = [[-1.5, -2.25, 0], [1.5, -2.25, 0], [1.5, 0.75, 0], [-1.5, 0.75, 0]]  # 3 m: ~37 px
    quad = trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]], process=False)
    m = r.upload(quad)
    red, blue = (0.9, 0.05, 0.05), (0.05, 0.05, 0.9)
    plain = r.render([DrawItem(m, np.eye(4), Material("paint", red))], camera=cam)
    striped = r.render([DrawItem(m, np.eye(4), Material("paint", red, pattern=pattern, color2=blue,
                                                        period=0.5))], camera=cam)
    fg = plain.rgba[..., 3] == 255
    assert fg.sum() > 100 and np.array_equal(fg, striped.rgba[..., 3] == 255)
    px = striped.rgba[fg][:, :3].astype(int)
    bluish = px[:, 2] > px[:, 0]
    assert 0.1 < bluish.mean() < 0.9  # both colours show
    assert (plain.rgba[fg][:, 0] > plain.rgba[fg][:, 2]).all()  # the plain quad is red throughout
    m.release()
    r.release()


def test_material_rejects_bad_pattern_fields():
    with pytest.raises(ValueError, match="pattern"):
        Material("paint", (0.5, 0.5, 0.5), pattern=9)
    with pytest.raises(ValueError, match="color2"):
        Material("paint", (0.5, 0.5, 0.5), color2=(2.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="period"):
        Material("paint", (0.5, 0.5, 0.5), period=0.0)
