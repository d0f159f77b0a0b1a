"""Offscreen rasteriser: moderngl on EGL (Mesa llvmpipe without a GPU), the SPEC pinhole camera.

Two passes per frame over the same GPU buffers:

1. shading, multisampled (MSAA): Blinn-Phong with a Schlick Fresnel term and a sky/ground environment,
   the albedo optionally patterned (stripes, checks, spots of a second colour in the mesh's frame),
   written as sRGB with coverage alpha (transparent background);
2. geometry, one sample per pixel: metric depth (camera Z - C_z) and the index of the item seen,
   for keypoint visibility.

Camera (SPEC §1): world X right, Y down, Z forward; a camera {K, C, R} (R world -> camera), given
per frame. The GL clip matrix maps a world point to window coordinates equal to the COCO pixel
coordinates (u, v) of `geometry.camera.project` -- GL window row j covers v in [j, j+1) and is read
back as image row j, so image row 0 is the top of the picture and pixel centres are (i + 0.5, j + 0.5)
in both. Meshes are uploaded once (`Renderer.upload`) and placed per frame by 4 x 4 model matrices.

Only the frame's **region** is rasterised: the integer pixel rectangle that holds the projection of
every item's bounding box (a few pixels of margin), drawn into a framebuffer of that size with the
principal point shifted by the region's corner, and pasted into a transparent full-size image. The
pixel grid and the sample positions are the full frame's, so the result is the full render's (up to
the rounding of the shifted projection), while clearing, MSAA resolve, read-back and un-premultiplying
cost the region's pixels, not the image's: a bicycle 12 m away fills a twentieth of a 512 x 512 frame.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bike8d.errors import Bike8dError
from bike8d.geometry.box3d import CORNER_BITS
from bike8d.geometry.camera import Camera
from bike8d.render.lighting import Lighting

NEAR = 0.3  # clip planes, metres of camera depth
FAR = 200.0
DEFAULT_SAMPLES = 4  # MSAA samples per pixel
SMOOTH_ANGLE_DEG = 40.0  # faces meeting at a sharper angle than this keep their own normal
SYSTEM_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1"  # Debian/Ubuntu: EGL + llvmpipe

_VERTEX = """
#version 330
uniform mat4 u_model;
uniform mat4 u_viewproj;
in vec3 in_pos;
in vec3 in_normal;
out vec3 v_world;
out vec3 v_normal;
out vec3 v_local;
void main() {
    vec4 w = u_model * vec4(in_pos, 1.0);
    v_world = w.xyz;
    v_local = in_pos;
    v_normal = mat3(u_model) * in_normal;
    gl_Position = u_viewproj * w;
}
"""

_SHADE = """
#version 330
uniform vec3 u_cam;
uniform vec3 u_albedo;      // linear RGB
uniform vec3 u_albedo2;     // the pattern's second colour, linear RGB
uniform int u_pattern;      // assets.materials.PATTERNS: 0 plain, 1 stripes, 2 checker, 3 spots
uniform float u_period;     // pattern period, metres in the mesh frame
uniform float u_metallic;
uniform float u_roughness;
uniform vec3 u_key_dir;
uniform vec3 u_key_col;
uniform vec3 u_fill_dir;
uniform vec3 u_fill_col;
uniform vec3 u_sky;
uniform vec3 u_ground;
in vec3 v_world;
in vec3 v_normal;
in vec3 v_local;
out vec4 f_color;
const vec3 UP = vec3(0.0, -1.0, 0.0);   // world Y is down

float pattern(vec3 p) {                  // 1 where the second colour shows
    vec3 q = p / u_period;
    if (u_pattern == 1) return step(0.5, fract(dot(q, vec3(0.8, 0.5, 0.33))));
    if (u_pattern == 2) return mod(floor(q.x) + floor(q.y) + floor(q.z), 2.0);
    // a lattice of balls, turned off the mesh axes so that planes through them cut spots of every size
    vec3 r = mat3(0.82, -0.41, 0.40, 0.51, 0.85, -0.13, -0.29, 0.32, 0.90) * q;
    if (u_pattern == 3) return 1.0 - step(0.35, length(fract(r) - 0.5));
    return 0.0;
}

vec3 light(vec3 n, vec3 v, vec3 l, vec3 c, vec3 diff, vec3 f0, float shin) {
    float ndl = max(dot(n, l), 0.0);
    vec3 h = normalize(l + v);
    vec3 fres = f0 + (1.0 - f0) * pow(1.0 - max(dot(h, v), 0.0), 5.0);
    float spec = (shin + 8.0) / 25.13 * pow(max(dot(n, h), 0.0), shin);
    return c * ndl * (diff + fres * spec);
}

void main() {
    vec3 n = normalize(v_normal);
    vec3 v = normalize(u_cam - v_world);
    if (dot(n, v) < 0.0) n = -n;                  // two-sided
    vec3 albedo = mix(u_albedo, u_albedo2, pattern(v_local));
    vec3 f0 = mix(vec3(0.04), albedo, u_metallic);
    vec3 diff = albedo * (1.0 - u_metallic);
    float shin = exp2(mix(10.0, 1.0, u_roughness));
    vec3 col = light(n, v, normalize(u_key_dir), u_key_col, diff, f0, shin)
             + light(n, v, normalize(u_fill_dir), u_fill_col, diff, f0, shin);
    float up = 0.5 + 0.5 * dot(n, UP);
    col += diff * mix(u_ground, u_sky, up);
    vec3 r = reflect(-v, n);
    float sky = smoothstep(-0.3 - u_roughness, 0.3 + u_roughness, dot(r, UP));
    vec3 env = mix(u_ground, u_sky * 2.0, sky);
    vec3 fr = f0 + (1.0 - f0) * pow(1.0 - max(dot(n, v), 0.0), 5.0) * (1.0 - u_roughness);
    col += fr * env * (1.0 - 0.6 * u_roughness);
    f_color = vec4(pow(clamp(col, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
"""

_GEOMETRY = """
#version 330
uniform vec3 u_cam;
uniform vec3 u_axis;        // camera optical axis in the world
uniform float u_index;      // item index + 1 (0 = background)
in vec3 v_world;
in vec3 v_normal;
out vec2 f_out;
void main() {
    f_out = vec2(dot(v_world - u_cam, u_axis), u_index);
}
"""


def gl_projection(K: np.ndarray, width: int, height: int, near: float = NEAR, far: float = FAR) -> np.ndarray:
    """(4, 4) camera-frame -> GL clip matrix whose window coordinates are the pixels (u, v) of K.

    x_ndc = 2 u / W - 1 and y_ndc = 2 v / H - 1 (no y flip: GL row j is image row j on read-back);
    depth z in [near, far] maps to z_ndc in [-1, 1].
    """
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    P = np.zeros((4, 4))
    P[0] = [2 * fx / width, 2 * s / width, 2 * cx / width - 1, 0]
    P[1] = [0, 2 * fy / height, 2 * cy / height - 1, 0]
    P[2] = [0, 0, (far + near) / (far - near), -2 * far * near / (far - near)]
    P[3] = [0, 0, 1, 0]
    return P


def view_matrix(camera: Camera) -> np.ndarray:
    """(4, 4) world -> camera frame: x_c = R (X - C) (SPEC §1)."""
    R = np.asarray(camera.R, float)
    V = np.eye(4)
    V[:3, :3] = R
    V[:3, 3] = -R @ np.asarray(camera.C, float)
    return V


def view_projection(camera: Camera, near: float = NEAR, far: float = FAR,
                    region: tuple[int, int, int, int] | None = None, size: tuple[int, int] | None = None
                    ) -> np.ndarray:
    """(4, 4) world -> clip. With region (x0, y0, x1, y1) the window is that pixel rectangle of the image
    (principal point shifted by its corner), drawn into a framebuffer of `size` (w, h) >= its extent."""
    K = np.asarray(camera.K, float).copy()
    W, H = camera.width, camera.height
    if region is not None:
        K[0, 2] -= region[0]
        K[1, 2] -= region[1]
        W, H = size or (region[2] - region[0], region[3] - region[1])
    return gl_projection(K, W, H, near, far) @ view_matrix(camera)


REGION_MARGIN = 2  # pixels around the projected bounding boxes
REGION_QUANTUM = 64  # framebuffers are allocated in multiples of this many pixels (few distinct sizes)
MAX_TARGETS = 6  # framebuffer sets kept (least recently used released): random cameras vary the size


def frame_region(camera: Camera, boxes: np.ndarray, margin: int = REGION_MARGIN) -> tuple[int, int, int, int]:
    """The integer pixel rectangle (x0, y0, x1, y1) of the image covering world boxes' projections.

    boxes: (N, 8, 3) world corners of the items' bounding boxes. The whole image when a corner lies
    behind the near plane (its projection is unbounded); an empty rectangle when nothing is in view.
    """
    W, H = camera.width, camera.height
    pts = np.asarray(boxes, float).reshape(-1, 3)
    xc = camera.to_camera(pts)
    if len(pts) == 0 or (xc[:, 2] <= NEAR).any():
        return 0, 0, W, H
    uv = (xc @ np.asarray(camera.K, float).T)[:, :2] / xc[:, 2:3]
    x0, y0 = np.floor(uv.min(0)).astype(int) - margin
    x1, y1 = np.ceil(uv.max(0)).astype(int) + margin
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
    if x1 <= x0 or y1 <= y0:
        return 0, 0, 0, 0
    return int(x0), int(y0), int(x1), int(y1)


def vertex_data(mesh) -> np.ndarray:
    """Un-indexed triangle soup (F * 3, 6) float32: position and normal per corner.

    Smooth vertex normals where the surface is smooth; a face keeps its own normal at creases sharper
    than SMOOTH_ANGLE_DEG (tubes look round, cut ends and pedal cages stay crisp).
    """
    faces = np.asarray(mesh.faces)
    pos = np.asarray(mesh.vertices, float)[faces]  # (F, 3, 3)
    fn = np.asarray(mesh.face_normals, float)  # (F, 3)
    vn = np.asarray(mesh.vertex_normals, float)[faces]  # (F, 3, 3)
    smooth = np.einsum("fcd,fd->fc", vn, fn) > np.cos(np.deg2rad(SMOOTH_ANGLE_DEG))  # (F, 3)
    nrm = np.where(smooth[..., None], vn, fn[:, None, :])
    return np.concatenate([pos, nrm], -1).reshape(-1, 6).astype(np.float32)


def _mesh_corners(mesh) -> np.ndarray:
    """(8, 3) corners of a mesh's axis-aligned bounding box, in its own frame."""
    lo, hi = np.asarray(mesh.bounds, float)
    return np.where(CORNER_BITS, hi, lo)


def srgb_to_linear(c) -> np.ndarray:
    c = np.clip(np.asarray(c, float), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


class GpuMesh:
    """A mesh's triangle soup in a GPU buffer, with one vertex array per pass."""

    def __init__(self, renderer: Renderer, mesh):
        data = vertex_data(mesh)
        self._renderer = renderer
        self._ctx = renderer.ctx
        self.num_vertices = len(data)
        self.vbo = self._ctx.buffer(data.tobytes())
        fmt = [(self.vbo, "3f 3f", "in_pos", "in_normal")]
        self.vao_shade = self._ctx.vertex_array(renderer.shade_prog, fmt)
        self.vao_geom = self._ctx.vertex_array(renderer.geom_prog, [(self.vbo, "3f 12x", "in_pos")])
        self.corners = _mesh_corners(mesh)  # (8, 3) bounding box, mesh frame

    def update(self, mesh) -> None:
        """Replace the vertices (same triangle count: written in place; else a new buffer)."""
        data = vertex_data(mesh)
        if len(data) == self.num_vertices:
            self.vbo.write(data.tobytes())
            self.corners = _mesh_corners(mesh)
            return
        self.release()
        self.__init__(self._renderer, mesh)

    def release(self) -> None:
        for o in (self.vao_shade, self.vao_geom, self.vbo):
            o.release()


@dataclass
class DrawItem:
    """One mesh placed in the world for one frame."""

    mesh: GpuMesh
    model: np.ndarray  # (4, 4) mesh frame -> world
    material: object  # .color (sRGB 3), .metallic, .roughness, optional .pattern, .color2, .period
    # (assets.materials.Material)

    def world_corners(self) -> np.ndarray:
        """(8, 3) the mesh's bounding box placed in the world."""
        M = np.asarray(self.model, float)
        return self.mesh.corners @ M[:3, :3].T + M[:3, 3]


@dataclass
class RenderResult:
    """One rendered frame."""

    rgba: np.ndarray  # (H, W, 4) uint8, straight (not premultiplied) alpha, transparent background
    depth: np.ndarray  # (H, W) float32 camera depth z_c in metres; inf where nothing is seen
    index: np.ndarray  # (H, W) int32 index into the frame's items of the surface seen; -1 = background


def create_context():
    """A headless OpenGL 3.3+ context over EGL; a Bike8dError naming the system packages when absent."""
    import moderngl

    try:
        return moderngl.create_standalone_context(require=330, backend="egl")
    except Exception as e:  # noqa: BLE001 - any driver failure gets the same advice
        raise Bike8dError(
            f"cannot create an OpenGL context over EGL ({e}); install the system packages "
            f"'{SYSTEM_PACKAGES}' (Debian/Ubuntu: apt-get install {SYSTEM_PACKAGES}) or run scripts/setup.sh"
        ) from None


class Renderer:
    """Render DrawItems through a camera into an RGBA image, metric depth and an item-index map.

    Args:
        camera: the default camera of `render` (SPEC camera when None).
        samples: MSAA samples for the colour pass (1 disables anti-aliasing; clamped to the driver's max).
    """

    def __init__(self, camera: Camera | None = None, samples: int = DEFAULT_SAMPLES):
        self.camera = camera or Camera.default()
        self.ctx = create_context()
        ctx = self.ctx
        self.samples = max(1, min(int(samples), ctx.max_samples)) if samples > 1 else 0
        self.shade_prog = ctx.program(vertex_shader=_VERTEX, fragment_shader=_SHADE)
        self.geom_prog = ctx.program(vertex_shader=_VERTEX, fragment_shader=_GEOMETRY)
        self._targets: OrderedDict[tuple[int, int], tuple] = OrderedDict()

    def _target(self, w: int, h: int) -> tuple:
        """Framebuffers (multisampled colour, resolved colour, geometry) of at least w x h, by quantum."""
        q = REGION_QUANTUM
        size = (max(q, -(-w // q) * q), max(q, -(-h // q) * q))
        t = self._targets.get(size)
        if t is not None:
            self._targets.move_to_end(size)
        else:
            ctx = self.ctx
            t = (ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4, samples=self.samples)],
                                 depth_attachment=ctx.depth_renderbuffer(size, samples=self.samples)),
                 ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)]),
                 ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 2, dtype="f4")],
                                 depth_attachment=ctx.depth_renderbuffer(size)))
            self._targets[size] = t
            if len(self._targets) > MAX_TARGETS:
                for fbo in self._targets.popitem(last=False)[1]:
                    for a in (*fbo.color_attachments, fbo.depth_attachment):
                        if a is not None:
                            a.release()
                    fbo.release()
        return t

    def upload(self, mesh) -> GpuMesh:
        """Copy a trimesh.Trimesh (its own frame) to the GPU once; place it per frame with DrawItem.model."""
        return GpuMesh(self, mesh)

    def render(self, items: Sequence[DrawItem], lighting: Lighting | None = None,
               camera: Camera | None = None, region: tuple[int, int, int, int] | None = None) -> RenderResult:
        """Draw the items; returns the RGBA image, the depth map and the item-index map (row 0 = top).

        camera: this frame's camera (the renderer's own when None); region: the pixel rectangle to
        rasterise (`frame_region` of the items' bounding boxes when None).
        """
        import moderngl

        camera = camera or self.camera
        lighting = lighting or Lighting()
        W, H = camera.width, camera.height
        if region is None:
            region = _items_region(camera, items)
        x0, y0, x1, y1 = region
        rgba = np.zeros((H, W, 4), np.uint8)
        depth = np.full((H, W), np.inf, np.float32)
        index = np.full((H, W), -1, np.int32)
        if x1 <= x0 or y1 <= y0:
            return RenderResult(rgba=rgba, depth=depth, index=index)
        fbo_ms, fbo_rgba, fbo_geom = self._target(x1 - x0, y1 - y0)
        ctx = self.ctx
        self._use_camera(camera, region, fbo_ms.size)
        sp = self.shade_prog
        for name in ("key_dir", "key_color", "fill_dir", "fill_color"):
            sp[f"u_{name.replace('color', 'col')}"].value = tuple(getattr(lighting, name))
        sp["u_sky"].value = tuple(lighting.sky_color)
        sp["u_ground"].value = tuple(lighting.ground_color)
        models = [np.asarray(it.model, float).T.astype("f4").tobytes() for it in items]

        fbo_ms.use()
        fbo_ms.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        for it, m in zip(items, models):
            mat = it.material
            sp["u_model"].write(m)
            sp["u_albedo"].value = tuple(srgb_to_linear(mat.color))
            pattern = int(getattr(mat, "pattern", 0))
            sp["u_pattern"].value = pattern
            if pattern:
                sp["u_albedo2"].value = tuple(srgb_to_linear(mat.color2))
                sp["u_period"].value = float(mat.period)
            sp["u_metallic"].value = float(mat.metallic)
            sp["u_roughness"].value = float(mat.roughness)
            it.mesh.vao_shade.render(moderngl.TRIANGLES)
        ctx.copy_framebuffer(fbo_rgba, fbo_ms)  # MSAA resolve

        geom = self._geometry(items, models, fbo_geom, region)
        w, h = x1 - x0, y1 - y0
        rgba[y0:y1, x0:x1] = _unpremultiply(
            np.frombuffer(fbo_rgba.read(viewport=(0, 0, w, h), components=4), np.uint8).reshape(h, w, 4))
        idx = geom[..., 1].astype(np.int32) - 1
        index[y0:y1, x0:x1] = idx
        depth[y0:y1, x0:x1] = np.where(idx >= 0, geom[..., 0], np.inf)
        return RenderResult(rgba=rgba, depth=depth, index=index)

    def _use_camera(self, camera: Camera, region, size: tuple[int, int]) -> None:
        """Depth test on, no culling, and both programs set to draw `region` of `camera`'s image into a
        framebuffer of `size` (every target of one size shares it)."""
        import moderngl

        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        viewproj = view_projection(camera, region=region, size=size).T.astype("f4").tobytes()
        for prog in (self.shade_prog, self.geom_prog):
            prog["u_viewproj"].write(viewproj)
            prog["u_cam"].value = tuple(float(c) for c in camera.C)
        self.geom_prog["u_axis"].value = tuple(float(a) for a in camera.axis)

    def _geometry(self, items, models: list[bytes], fbo_geom, region) -> np.ndarray:
        """The one-sample geometry pass into fbo_geom (programs already set up) -> (h, w, 2) float32
        (camera depth, item index + 1) over the region."""
        import moderngl

        gp = self.geom_prog
        fbo_geom.use()
        fbo_geom.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        for k, (it, m) in enumerate(zip(items, models)):
            gp["u_model"].write(m)
            gp["u_index"].value = float(k + 1)
            it.mesh.vao_geom.render(moderngl.TRIANGLES)
        w, h = region[2] - region[0], region[3] - region[1]
        return np.frombuffer(fbo_geom.read(viewport=(0, 0, w, h), components=2, dtype="f4"),
                             np.float32).reshape(h, w, 2)

    def silhouette(self, items: Sequence[DrawItem], camera: Camera | None = None) -> np.ndarray:
        """(H, W) bool: the pixels whose centre some item covers (one sample a pixel, nothing else drawn)
        -- e.g. the bicycle alone, parts hidden behind its rider included."""

        camera = camera or self.camera
        mask = np.zeros((camera.height, camera.width), bool)
        region = _items_region(camera, items)
        x0, y0, x1, y1 = region
        if x1 <= x0 or y1 <= y0:
            return mask
        fbo_geom = self._target(x1 - x0, y1 - y0)[2]
        self._use_camera(camera, region, fbo_geom.size)
        models = [np.asarray(it.model, float).T.astype("f4").tobytes() for it in items]
        mask[y0:y1, x0:x1] = self._geometry(items, models, fbo_geom, region)[..., 1] > 0
        return mask

    def release(self) -> None:
        self.ctx.release()


def _items_region(camera: Camera, items: Sequence[DrawItem]) -> tuple[int, int, int, int]:
    return frame_region(camera, np.stack([it.world_corners() for it in items])) if items else (0, 0, 0, 0)


def _unpremultiply(rgba: np.ndarray) -> np.ndarray:
    """MSAA resolve averages in the transparent background: divide colour by coverage on edge pixels."""
    out = rgba.copy()
    a = rgba[..., 3]
    edge = (a > 0) & (a < 255)  # (H, W); interior pixels are already straight colour
    ae = a[edge].astype(np.float32)[:, None]  # (E, 1)
    out[edge, :3] = np.clip(np.rint(rgba[edge, :3] * (255.0 / ae)), 0, 255).astype(np.uint8)
    return out
