"""The rasteriser: pixel-exact SPEC projection, metric depth, item index, anti-aliasing, determinism."""

import numpy as np
import pytest
import trimesh

from bike8d.assets.materials import Material
from bike8d.geometry.camera import Camera
from bike8d.render.renderer import DrawItem, Renderer, gl_projection

SIZE = 128
GREY = Material("paint", (0.5, 0.5, 0.5))


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(Camera.default(SIZE), samples=4)
    yield r
    r.release()


def _rect(cam: Camera, u0, u1, v0, v1, depth):
    """A camera-facing rectangle at `depth` whose projection is exactly [u0, u1) x [v0, v1)."""
    fx, cx, fy, cy = cam.K[0, 0], cam.K[0, 2], cam.K[1, 1], cam.K[1, 2]
    X = lambda u: (u - cx) * depth / fx + cam.C[0]
    Y = lambda v: (v - cy) * depth / fy + cam.C[1]
    Z = cam.C[2] + depth
    v = np.array([[X(u0), Y(v0), Z], [X(u1), Y(v0), Z], [X(u1), Y(v1), Z], [X(u0), Y(v1), Z]])
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def test_projection_is_pixel_exact_and_top_down(renderer):
    # Top-left of the image (small u, small v): a y flip or a half-pixel shift would move the box.
    cam = renderer.camera
    m = renderer.upload(_rect(cam, 10, 50, 20, 36, depth=9.0))
    out = renderer.render([DrawItem(m, np.eye(4), GREY)])
    ys, xs = np.nonzero(out.rgba[..., 3] >= 128)
    assert (xs.min(), xs.max() + 1, ys.min(), ys.max() + 1) == (10, 50, 20, 36)
    assert out.rgba[25, 20, 3] == 255 and out.rgba[100, 100, 3] == 0
    np.testing.assert_allclose(out.depth[20:36, 10:50], 9.0, atol=1e-4)
    assert np.isinf(out.depth[100, 100]) and out.index[100, 100] == -1 and out.index[25, 20] == 0
    m.release()


def test_depth_order_and_index(renderer):
    cam = renderer.camera
    near = renderer.upload(_rect(cam, 30, 60, 30, 60, depth=8.0))
    far = renderer.upload(_rect(cam, 40, 90, 40, 90, depth=10.0))
    red = Material("paint", (0.9, 0.0, 0.0))
    out = renderer.render([DrawItem(far, np.eye(4), GREY), DrawItem(near, np.eye(4), red)])
    assert out.index[45, 45] == 1 and out.index[80, 80] == 0  # the nearer one wins where both are
    assert abs(out.depth[45, 45] - 8.0) < 1e-4 and abs(out.depth[80, 80] - 10.0) < 1e-4
    assert out.rgba[45, 45, 0] > 3 * out.rgba[45, 45, 1]  # red shading on the near one
    # Model matrices move the uploaded mesh: 0.5 m further away -> depth + 0.5.
    T = np.eye(4)
    T[2, 3] = 0.5
    out2 = renderer.render([DrawItem(near, T, red)])
    assert abs(out2.depth[45, 45] - 8.5) < 1e-4
    near.release()
    far.release()


def test_antialiased_edges_and_determinism(renderer):
    tri = trimesh.Trimesh([[-1, -1.5, 0], [1.2, -0.9, 0], [-0.5, 0.6, 0]], [[0, 1, 2]], process=False)
    m = renderer.upload(tri)
    a = renderer.render([DrawItem(m, np.eye(4), GREY)])
    b = renderer.render([DrawItem(m, np.eye(4), GREY)])
    assert np.array_equal(a.rgba, b.rgba) and np.array_equal(a.depth, b.depth)
    alpha = a.rgba[..., 3]
    assert ((alpha > 0) & (alpha < 255)).sum() > 20  # MSAA coverage on the slanted edges
    m.release()


def test_gl_projection_matches_pinhole():
    K = Camera.default(SIZE).K
    P = gl_projection(K, SIZE, SIZE)
    X = np.array([0.3, -0.2, 7.0, 1.0])  # camera frame
    clip = P @ X
    ndc = clip[:2] / clip[3]
    uv = (ndc + 1) / 2 * SIZE
    expect = (K @ X[:3])[:2] / X[2]
    np.testing.assert_allclose(uv, expect, atol=1e-9)
