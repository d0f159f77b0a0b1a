"""The viewer writes PNG (3 views) and GLB files of posed bicycles."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from bike8d.assets.viewer import GLTF_FROM_WORLD, posed_scene, render_camera, show
from bike8d.errors import Bike8dError
from bike8d.kinematics.keypoints import FRONT_WHEEL_CENTER


def test_png_three_views(tmp_path):
    out = show("bmx-1", np.array([30.0, 20, 0, -30, 0, 0, 0, 0]), str(tmp_path / "v.png"))
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[1] == 3 * img.shape[0] - 60
    third = img.shape[1] // 3
    for k in range(3):  # each panel has drawn content
        panel = img[20:, k * third:(k + 1) * third]
        assert (np.abs(panel.astype(int) - 250).sum(-1) > 60).mean() > 0.02


def test_glb_round_trip(tmp_path):
    p = np.array([0.0, 30, 0, 0, 0, 0.5, 0, 0])
    out = show(0, p, str(tmp_path / "b.glb"))
    scene = trimesh.load(out)
    assert isinstance(scene, trimesh.Scene) and len(scene.geometry) > 20
    items, kp = posed_scene(0, p)
    hub = next(v for name, v, f, m in items if name == "front_hub")
    np.testing.assert_allclose((hub.min(0) + hub.max(0)) / 2, kp[FRONT_WHEEL_CENTER], atol=1e-9)
    g = scene.geometry["front_hub"]
    want = (np.c_[hub, np.ones(len(hub))] @ GLTF_FROM_WORLD.T)[:, :3]
    np.testing.assert_allclose(g.bounds.mean(0), (want.min(0) + want.max(0)) / 2, atol=1e-5)


def test_camera_render_has_bicycle_in_the_middle():
    img = np.asarray(render_camera(5, np.zeros(8), size=128))
    fg = np.abs(img.astype(int) - 250).sum(-1) > 30
    ys, xs = np.nonzero(fg)
    assert fg.mean() > 0.01 and 30 < xs.mean() < 98


def test_bad_extension(tmp_path):
    with pytest.raises(Bike8dError, match=r"\.glb or \.png"):
        show(0, np.zeros(8), str(tmp_path / "x.obj"))
