"""A posed bicycle (and optional rider) -> one annotated frame: image, depth, 2D/3D keypoints, box.

The bicycle's pieces are uploaded to the GPU once per bicycle (cached by name) and articulated per
frame with `Bicycle.posed_pieces(pose)` model matrices; rider meshes (already posed in the body frame
by `assets.rider.mount`) are written into reused GPU buffers each frame.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from bike8d.geometry.camera import Camera, depth, project
from bike8d.kinematics.articulation import body_transform, repose
from bike8d.kinematics.keypoints import GROUND, VIS_OUTSIDE
from bike8d.render.lighting import Lighting
from bike8d.render.renderer import DEFAULT_SAMPLES, DrawItem, GpuMesh, Renderer, RenderResult
from bike8d.render.visibility import keypoint_owners, keypoint_visibility, tight_box

BICYCLE_CACHE = 32  # bicycles kept on the GPU per renderer


@dataclass
class Frame:
    """One rendered, annotated frame (SPEC §5 quantities)."""

    image: RenderResult  # rgba (H, W, 4) uint8, depth (H, W), index (H, W)
    keypoints_3d: np.ndarray  # (11, 3) world, metres
    keypoints: np.ndarray  # (11, 3) [u, v, vis]; vis 0 rows are (0, 0, 0)
    bbox: np.ndarray  # (4,) tight [x, y, w, h] of alpha >= 0.5
    area: int  # foreground pixels (alpha >= 0.5)
    num_bicycle_items: int  # items 0..n-1 of image.index are bicycle pieces, the rest the rider
    bbox_bicycle: np.ndarray  # (4,) tight box of the bicycle alone (hidden parts too); bbox without rider


@dataclass
class _GpuBicycle:
    meshes: list[GpuMesh]
    owners: list[frozenset[int]]
    tolerance: np.ndarray  # (11,)


class SceneRenderer:
    """Render bicycles (with optional riders) through a camera (one per frame, or the default given here);
    keeps GPU copies of the bicycles."""

    def __init__(self, camera: Camera | None = None, samples: int = DEFAULT_SAMPLES):
        self.camera = camera or Camera.default()
        self.renderer = Renderer(self.camera, samples=samples)
        self._bicycles: OrderedDict[str, _GpuBicycle] = OrderedDict()
        self._rider_meshes: list[GpuMesh] = []

    def _gpu_bicycle(self, bicycle) -> _GpuBicycle:
        g = self._bicycles.get(bicycle.name)
        if g is not None:
            self._bicycles.move_to_end(bicycle.name)
            return g
        meshes = [p.mesh for p in bicycle.pieces]
        owners, tol = keypoint_owners(bicycle.keypoints, meshes, no_owner=(GROUND,))
        g = _GpuBicycle([self.renderer.upload(m) for m in meshes], owners, tol)
        self._bicycles[bicycle.name] = g
        if len(self._bicycles) > BICYCLE_CACHE:
            for m in self._bicycles.popitem(last=False)[1].meshes:
                m.release()
        return g

    def _gpu_rider(self, pieces: Sequence) -> list[GpuMesh]:
        for k, p in enumerate(pieces):
            if k < len(self._rider_meshes):
                self._rider_meshes[k].update(p.mesh)
            else:
                self._rider_meshes.append(self.renderer.upload(p.mesh))
        return self._rider_meshes[: len(pieces)]

    def render(self, bicycle, pose: np.ndarray, rider_pieces: Sequence | None = None,
               lighting: Lighting | None = None, camera: Camera | None = None,
               looks: Callable | None = None) -> Frame:
        """Render `bicycle` at `pose` (8,) (degrees, metres), with rider pieces (body frame) if given,
        through `camera` (the renderer's default when None); `looks` maps each piece's material to the
        one drawn (render.appearance.RandomLooks; the pieces' own when None)."""
        cam = camera or self.camera
        looks = looks or (lambda material: material)
        pose = np.asarray(pose, float).reshape(8)
        g = self._gpu_bicycle(bicycle)
        slot = {id(piece): k for k, piece in enumerate(bicycle.pieces)}
        items: list[DrawItem] = [None] * len(bicycle.pieces)  # in piece order: owners index these
        for piece, T in bicycle.posed_pieces(pose):
            k = slot[id(piece)]
            items[k] = DrawItem(g.meshes[k], np.asarray(T, float), looks(piece.material))
        n_bike = len(items)
        if rider_pieces:
            world = body_transform(torch.as_tensor(pose)).numpy()  # (4, 4) body -> world
            gpu = self._gpu_rider(rider_pieces)
            items += [DrawItem(m, world, looks(p.material)) for m, p in zip(gpu, rider_pieces)]
        img = self.renderer.render(items, lighting, cam)

        k3 = repose(np.asarray(bicycle.keypoints, float), pose)  # (11, 3) world
        uv = project(k3, cam.K, cam.C, cam.R)  # (11, 2)
        z = depth(k3, cam.C, cam.R)
        vis = keypoint_visibility(uv, z, img.depth, img.index, g.owners, g.tolerance)
        kp = np.concatenate([uv, vis[:, None]], 1)  # (11, 3)
        kp[vis == VIS_OUTSIDE] = 0.0
        bbox, area = tight_box(img.rgba[..., 3])
        bbox_bicycle = bbox
        if n_bike < len(items):  # the bicycle's own pixels, the rider not drawn
            bbox_bicycle = tight_box(self.renderer.silhouette(items[:n_bike], cam).view(np.uint8), 1)[0]
        return Frame(img, k3, kp, bbox, area, n_bike, bbox_bicycle)

    def release(self) -> None:
        self.renderer.release()
