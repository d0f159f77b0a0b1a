"""Procedural assets: parametric bicycles (meshes per rigid part + canonical keypoints), the bicycle
catalogue, riders, and a viewer. See bicycle.py for the frame conventions."""

from bike8d.assets.bicycle import PARTS, Bicycle, BicycleParams, MeshPiece, build_bicycle
from bike8d.assets.catalogue import CATALOGUE, get_bicycle, random_bicycle
from bike8d.assets.materials import Material

__all__ = ["PARTS", "Bicycle", "BicycleParams", "MeshPiece", "Material", "build_bicycle", "CATALOGUE",
           "get_bicycle", "random_bicycle"]
