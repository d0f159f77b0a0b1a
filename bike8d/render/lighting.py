"""Lights and materials for the shader: a key and a fill directional light plus hemispherical ambient.

Directions are world vectors (X right, Y down, Z forward) pointing from the scene *towards* the light.
Colours are linear RGB (the shader converts material sRGB colours to linear and back).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Ranges of the randomised lighting (intensities are multipliers of a white light of radiance 1).
KEY_INTENSITY = (1.6, 3.0)
FILL_INTENSITY = (0.2, 0.8)
AMBIENT_INTENSITY = (0.25, 0.6)
KEY_ELEVATION_DEG = (15.0, 75.0)  # above the horizon
FILL_ELEVATION_DEG = (-10.0, 40.0)
LIGHT_TINT = 0.08  # +- per channel colour temperature jitter


@dataclass(frozen=True)
class Lighting:
    """Key + fill directional lights and a sky/ground ambient term (linear RGB)."""

    key_dir: tuple[float, float, float] = (0.4, -0.8, -0.45)
    key_color: tuple[float, float, float] = (2.2, 2.2, 2.2)
    fill_dir: tuple[float, float, float] = (-0.6, -0.2, -0.5)
    fill_color: tuple[float, float, float] = (0.45, 0.45, 0.5)
    sky_color: tuple[float, float, float] = (0.45, 0.48, 0.55)
    ground_color: tuple[float, float, float] = (0.22, 0.2, 0.18)

    def to_json(self) -> dict:
        return {k: [round(float(x), 5) for x in getattr(self, k)] for k in self.__dataclass_fields__}


def _direction(azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """Unit world vector towards a light at an azimuth about -Y (up) and an elevation above the ground."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    d = np.array([np.cos(el) * np.sin(az), -np.sin(el), -np.cos(el) * np.cos(az)])
    return tuple(float(x) for x in d / np.linalg.norm(d))


def sample_lighting(rng: np.random.Generator) -> Lighting:
    """Random key/fill/ambient lighting: directions, intensities and slight colour tints."""

    def tint(scale: float) -> tuple[float, float, float]:
        return tuple(float(scale * (1 + rng.uniform(-LIGHT_TINT, LIGHT_TINT))) for _ in range(3))

    key_az = rng.uniform(-180.0, 180.0)
    fill_az = key_az + 180.0 + rng.uniform(-60.0, 60.0)  # roughly opposite the key
    amb = rng.uniform(*AMBIENT_INTENSITY)
    return Lighting(
        key_dir=_direction(key_az, rng.uniform(*KEY_ELEVATION_DEG)),
        key_color=tint(rng.uniform(*KEY_INTENSITY)),
        fill_dir=_direction(fill_az, rng.uniform(*FILL_ELEVATION_DEG)),
        fill_color=tint(rng.uniform(*FILL_INTENSITY)),
        sky_color=tint(amb),
        ground_color=tint(amb * rng.uniform(0.3, 0.6)),
    )
