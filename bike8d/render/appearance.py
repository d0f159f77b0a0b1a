"""Random appearance: every material of a frame redrawn, and the lights' exposure and white balance.

Domain randomisation in the generator (`bike8d synth --appearance random`, docs/data.md), after Tobin
et al. 2017: randomise past what looks real rather than towards a prettier render, so that a network
trained on renders treats colour, finish and texture as noise. Per frame, each distinct material of
the bicycle and the rider gets

- any colour (hue uniform, saturation and value wide), or for tyres mostly black;
- a finish: matte, glossy or metallic (metal parts stay metallic, tyres and skin matte);
- with PATTERN_P a procedural pattern of a second colour (stripes, checks or spots, 1.5-30 cm), drawn
  by the renderer in the part's own frame, so it moves with the part;

parts that share a material (the tubes of one frame) keep sharing it. The lights keep their
directions; their exposure changes by EXPOSURE_STOPS and their white balance by WHITE_BALANCE. Geometry
is untouched: poses, keypoints, visibility and boxes are those of the catalogue's look.
"""

from __future__ import annotations

import colorsys
from dataclasses import replace

import numpy as np

from bike8d.assets.materials import PATTERNS, RGB, Material
from bike8d.render.lighting import Lighting

PATTERN_P = 0.35  # a material gets a pattern this often (never tyres, skin or metal)
PERIOD_M = (0.015, 0.3)  # pattern period, metres (log-uniform)
BLACK_TYRE_P = 0.7  # most tyres stay near black, as on the road
SKIN_KEEP_P = 0.5  # skin keeps a human tone this often, else any colour
EXPOSURE_STOPS = (-1.0, 0.7)  # every light scaled by 2 ** U(stops)
WHITE_BALANCE = 0.25  # red and blue gains 1 +- this (opposite signs: colour temperature), green 1
METALS = frozenset({"chrome", "aluminium", "black_metal", "chain"})
MATTE_ONLY = frozenset({"tyre", "skin", "hair"})
HUMAN = frozenset({"skin", "hair"})  # kept in their own tones with RandomLooks(human=True)


def random_colour(rng: np.random.Generator, value: tuple[float, float] = (0.04, 1.0)) -> RGB:
    """An sRGB colour: hue uniform, saturation U(0, 1), value U(value)."""
    rgb = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(), rng.uniform(*value))
    return tuple(float(np.clip(c, 0.0, 1.0)) for c in rgb)


def _finish(rng: np.random.Generator, name: str) -> tuple[float, float]:
    """(metallic, roughness) for a material kind."""
    if name in MATTE_ONLY:
        return 0.0, float(rng.uniform(0.55, 0.95))
    kind = "metallic" if name in METALS else rng.choice(["matte", "glossy", "metallic"])
    if kind == "metallic":
        return float(rng.uniform(0.6, 1.0)), float(rng.uniform(0.1, 0.55))
    if kind == "glossy":
        return float(rng.uniform(0.0, 0.15)), float(rng.uniform(0.08, 0.4))
    return 0.0, float(rng.uniform(0.6, 1.0))


def random_material(material: Material, rng: np.random.Generator, human: bool = False) -> Material:
    """`material` redrawn: another colour, finish and maybe pattern; its name (kind) kept. human: skin and
    hair keep their own tone (scaled), so a rider's face and hair look human in every frame."""
    name = material.name
    if name == "tyre" and rng.uniform() < BLACK_TYRE_P:
        colour = random_colour(rng, (0.02, 0.15))
    elif (human and name in HUMAN) or (name == "skin" and rng.uniform() < SKIN_KEEP_P):
        colour = tuple(float(c) for c in np.clip(np.asarray(material.color) * rng.uniform(0.5, 1.15), 0, 1))
    else:
        colour = random_colour(rng)
    metallic, roughness = _finish(rng, name)
    pattern, colour2, period = 0, (0.0, 0.0, 0.0), material.period
    if name not in MATTE_ONLY | METALS and rng.uniform() < PATTERN_P:
        pattern = int(rng.integers(1, len(PATTERNS)))
        colour2 = random_colour(rng)
        period = float(np.exp(rng.uniform(*np.log(PERIOD_M))))
    return replace(material, color=colour, metallic=metallic, roughness=roughness, pattern=pattern,
                   color2=colour2, period=period)


class RandomLooks:
    """A frame's material map: each distinct material redrawn once, on first use, from `rng`."""

    def __init__(self, rng: np.random.Generator, human: bool = False):
        self.rng = rng
        self.human = human
        self._drawn: dict[Material, Material] = {}

    def __call__(self, material: Material) -> Material:
        if material not in self._drawn:
            self._drawn[material] = random_material(material, self.rng, self.human)
        return self._drawn[material]


def random_lighting(lighting: Lighting, rng: np.random.Generator) -> Lighting:
    """`lighting` with another exposure and white balance (directions kept)."""
    gain = 2.0 ** rng.uniform(*EXPOSURE_STOPS)
    t = rng.uniform(-WHITE_BALANCE, WHITE_BALANCE)
    wb = np.array([1.0 + t, 1.0, 1.0 - t]) * gain

    def scaled(c) -> tuple[float, float, float]:
        return tuple(float(x) for x in np.asarray(c, float) * wb)

    return replace(lighting, key_color=scaled(lighting.key_color), fill_color=scaled(lighting.fill_color),
                   sky_color=scaled(lighting.sky_color), ground_color=scaled(lighting.ground_color))
