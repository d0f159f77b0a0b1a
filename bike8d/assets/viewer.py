"""Look at a posed bicycle (and rider): a GLB file, or a PNG with side, front and top views.

The PNG views are orthographic along the world axes (SPEC §1: X right, Y down, Z forward):
"side" looks along +Z as the SPEC camera does (at the identity pose it sees the right side, front
wheel to the right), "front" looks along -X (from +X), "top" looks down along +Y. Meshes are drawn
flat-shaded with a painter's algorithm (PIL polygons, 2x supersampled); the 11 posed keypoints and the
skeleton are drawn on top, numbered (blue: the bicycle's left, red: right, green: centre line).
`render_camera` draws the same scene through a pinhole camera (the SPEC camera by default).
The GLB is in glTF's y-up frame: world (X, Y, Z) is written as (X, -Y, -Z).
"""

from __future__ import annotations

import os

import numpy as np
import torch
import trimesh
from PIL import Image, ImageDraw

from bike8d.assets.bicycle import Bicycle
from bike8d.assets.catalogue import get_bicycle
from bike8d.assets.materials import Material
from bike8d.atomic import write_bytes_atomic
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import body_transform, repose
from bike8d.kinematics.keypoints import LEFT_HANDLE, PEDAL_LEFT, PEDAL_RIGHT, RIGHT_HANDLE, SKELETON
from bike8d.kinematics.pose import NUM_PARAMS, pose_from_dict

# Views: (title, screen-right axis, screen-down axis, viewing direction), world frame.
VIEWS = (
    ("side (along +Z)", (1, 0, 0), (0, 1, 0), (0, 0, 1)),
    ("front (along -X)", (0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    ("top (along +Y)", (1, 0, 0), (0, 0, -1), (0, 1, 0)),
)
SUPERSAMPLE = 2
BACKGROUND = (250, 250, 248)
KP_LEFT, KP_RIGHT, KP_CENTRE = (40, 90, 230), (220, 40, 40), (20, 160, 60)
GLTF_FROM_WORLD = np.diag([1.0, -1.0, -1.0, 1.0])  # world y-down -> glTF y-up (rotation by 180 deg about X)


def _pose(pose) -> np.ndarray:
    if isinstance(pose, dict):
        return pose_from_dict(pose, fill_missing=True)
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (NUM_PARAMS,):
        raise Bike8dError(f"pose: expected {NUM_PARAMS} values, got shape {p.shape}")
    return p


Scene = list[tuple[str, np.ndarray, np.ndarray, Material]]  # [(name, vertices (n,3), faces (m,3), material)]


def posed_scene(bike, pose, rider=None) -> tuple[Scene, np.ndarray]:
    """World-frame meshes [(name, vertices (n, 3), faces (m, 3), material)] and keypoints (11, 3)."""
    b: Bicycle = get_bicycle(bike)
    pose = _pose(pose)
    items = []
    for pc, M in b.posed_pieces(pose):
        v = pc.mesh.vertices @ M[:3, :3].T + M[:3, 3]
        items.append((pc.name, v, np.asarray(pc.mesh.faces), pc.material))
    if rider is not None:
        try:
            from bike8d.assets.rider import get_rider, mount
        except ImportError as e:
            raise Bike8dError(f"riders are not available ({e})") from None
        W = body_transform(torch.as_tensor(pose)).numpy()
        for pc in mount(get_rider(rider), b, pose):
            v = pc.mesh.vertices @ W[:3, :3].T + W[:3, 3]
            items.append((pc.name, v, np.asarray(pc.mesh.faces), pc.material))
    kp = repose(np.asarray(b.keypoints, float), pose)
    return items, kp


def _shade(tris: np.ndarray, mats: list[Material], face_mat: np.ndarray, view_dir: np.ndarray,
           light: np.ndarray) -> np.ndarray:
    """Flat two-sided shading of triangles (m, 3, 3) -> uint8 colours (m, 3)."""
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
    nrm *= -np.sign(nrm @ view_dir)[:, None] + (nrm @ view_dir == 0)[:, None]  # face the viewer
    col = np.array([m.color for m in mats])[face_mat]
    metal = np.array([m.metallic for m in mats])[face_mat]
    rough = np.array([m.roughness for m in mats])[face_mat]
    diff = np.clip(nrm @ light, 0, 1)
    half = light - view_dir
    half /= np.linalg.norm(half)
    spec = np.clip(nrm @ half, 0, 1) ** (4 + 60 * (1 - rough)) * (0.15 + 0.6 * metal)
    c = col * (0.38 + 0.62 * diff)[:, None] + spec[:, None]
    return (np.clip(c, 0, 1) * 255).astype(np.uint8)


def _rasterise(img: Image.Image, xy: np.ndarray, depth: np.ndarray, tris: np.ndarray, mats, face_mat,
               view_dir, light) -> None:
    """Painter's algorithm: draw triangles far to near. xy (m, 3, 2) pixels, depth (m,) (larger = farther)."""
    colours = _shade(tris, mats, face_mat, view_dir, light)
    draw = ImageDraw.Draw(img)
    for i in np.argsort(-depth):
        t = xy[i]
        draw.polygon([(t[0, 0], t[0, 1]), (t[1, 0], t[1, 1]), (t[2, 0], t[2, 1])], fill=tuple(colours[i]))


def _gather(items):
    mats = [it[3] for it in items]
    tris = np.concatenate([v[f] for _, v, f, _ in items])  # (m, 3, 3)
    face_mat = np.concatenate([np.full(len(f), i) for i, (_, _, f, _) in enumerate(items)])
    return tris, mats, face_mat


def _kp_colour(i: int):
    if i in (LEFT_HANDLE, PEDAL_LEFT):
        return KP_LEFT
    if i in (RIGHT_HANDLE, PEDAL_RIGHT):
        return KP_RIGHT
    return KP_CENTRE


def _draw_keypoints(img: Image.Image, kp2: np.ndarray, scale: float) -> None:
    d = ImageDraw.Draw(img)
    for a, b in SKELETON:
        d.line([tuple(kp2[a]), tuple(kp2[b])], fill=(255, 200, 0), width=max(1, int(2 * scale)))
    r = 5 * scale
    for i, (x, y) in enumerate(kp2):
        d.ellipse([x - r, y - r, x + r, y + r], fill=_kp_colour(i), outline=(0, 0, 0))
        d.text((x + r + 1, y - 2 * r), str(i), fill=(0, 0, 0))


def render_views(bike, pose, rider=None, size: int = 512, keypoints: bool = True) -> Image.Image:
    """Side, front and top orthographic views side by side -> RGB image (3 size, size + 20)."""
    items, kp = posed_scene(bike, pose, rider)
    tris, mats, face_mat = _gather(items)
    pts = np.vstack([tris.reshape(-1, 3), kp])
    lo, hi = pts.min(0), pts.max(0)
    centre, extent = (lo + hi) / 2, float((hi - lo).max())
    S = size * SUPERSAMPLE
    scale = 0.9 * S / max(extent, 1e-6)
    out = Image.new("RGB", (3 * size, size + 20), BACKGROUND)
    for k, (title, right, down, fwd) in enumerate(VIEWS):
        right, down, fwd = (np.array(a, float) for a in (right, down, fwd))
        img = Image.new("RGB", (S, S), BACKGROUND)
        def proj(X, right=right, down=down):
            return np.stack([(X - centre) @ right * scale + S / 2, (X - centre) @ down * scale + S / 2], -1)

        light = -0.75 * fwd - 0.55 * down - 0.35 * right
        light /= np.linalg.norm(light)
        _rasterise(img, proj(tris), (tris.mean(1) - centre) @ fwd, tris, mats, face_mat, fwd, light)
        if keypoints:
            _draw_keypoints(img, proj(kp), SUPERSAMPLE)
        img = img.resize((size, size), Image.LANCZOS)
        out.paste(img, (k * size, 20))
        ImageDraw.Draw(out).text((k * size + 6, 4), title, fill=(0, 0, 0))
    return out


def render_camera(bike, pose, rider=None, size: int = 512, K=None, C=None, keypoints: bool = False,
                  background=BACKGROUND) -> Image.Image:
    """The posed scene through a pinhole camera with axes = world axes (SPEC §1; default camera scaled
    to `size`) -> RGB image (size, size)."""
    if K is None:
        f = 800.0 * size / 512
        K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]])
    C = np.array([0.0, -0.75, -12.0]) if C is None else np.asarray(C, float)
    items, kp = posed_scene(bike, pose, rider)
    tris, mats, face_mat = _gather(items)
    S = size * SUPERSAMPLE

    def proj(X):
        Y = X - C
        z = np.maximum(Y[..., 2], 1e-3)
        uv = np.stack([K[0, 0] * Y[..., 0] / z + K[0, 2], K[1, 1] * Y[..., 1] / z + K[1, 2]], -1)
        return uv * SUPERSAMPLE

    img = Image.new("RGB", (S, S), background)
    centroids = tris.mean(1)
    view = centroids - C
    view_dir = view.mean(0) / np.linalg.norm(view.mean(0))
    light = np.array([-0.4, -0.7, -0.6])
    light /= np.linalg.norm(light)
    _rasterise(img, proj(tris), np.linalg.norm(view, axis=1), tris, mats, face_mat, view_dir, light)
    if keypoints:
        _draw_keypoints(img, proj(kp), SUPERSAMPLE)
    return img.resize((size, size), Image.LANCZOS)


def _glb_scene(bike, pose, rider=None) -> trimesh.Scene:
    items, kp = posed_scene(bike, pose, rider)
    scene = trimesh.Scene()
    for name, v, f, m in items:
        mat = trimesh.visual.material.PBRMaterial(name=m.name, baseColorFactor=m.rgba8,
                                                  metallicFactor=m.metallic, roughnessFactor=m.roughness)
        mesh = trimesh.Trimesh(v, f, process=False, visual=trimesh.visual.TextureVisuals(material=mat))
        mesh.apply_transform(GLTF_FROM_WORLD)
        scene.add_geometry(mesh, geom_name=name)
    for i, x in enumerate(kp):
        s = trimesh.creation.icosphere(subdivisions=1, radius=0.015)
        s.apply_translation(x)
        s.apply_transform(GLTF_FROM_WORLD)
        s.visual.face_colors = (*_kp_colour(i), 255)
        scene.add_geometry(s, geom_name=f"keypoint_{i}")
    return scene


def show(bike, pose, out: str, rider=None) -> str:
    """Write the posed bicycle (and rider) to `out`: .glb (3D) or .png (side/front/top views).

    Args:
        bike: catalogue index or name, or a Bicycle.
        pose: (8,) pose in PARAMS order (degrees, metres) or a dict of named parameters.
        out: output file, ending in .glb or .png.
        rider: rider index or name (bike8d.assets.rider), or None.
    Returns:
        The path written.
    """
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".glb", ".png"):
        raise Bike8dError(f"--out {out!r}: expected a .glb or .png file")
    if ext == ".glb":
        data = _glb_scene(bike, pose, rider).export(file_type="glb")
    else:
        import io

        buf = io.BytesIO()
        render_views(bike, pose, rider).save(buf, format="PNG", optimize=True)
        data = buf.getvalue()
    write_bytes_atomic(out, data)
    return out
