"""Surface materials of the procedural assets: a name, an sRGB colour and two PBR numbers.

The renderer (bike8d.render) and the viewer shade with these; the GLB export writes them as
glTF metallic-roughness materials. Colours are sRGB in [0, 1]. A material may carry a procedural
pattern (stripes, checks or spots of a second colour, in the mesh's own frame): only the renderer
draws it (the generator's `--appearance random`, render.appearance); the viewer and the GLB export
show the base colour.
"""

from __future__ import annotations

from dataclasses import dataclass

RGB = tuple[float, float, float]
PATTERNS = ("plain", "stripes", "checker", "spots")  # Material.pattern indexes these


@dataclass(frozen=True)
class Material:
    """A surface: sRGB colour in [0, 1], metallic 0 (matte) .. 1 (metal), roughness 0 (mirror) .. 1."""

    name: str  # "paint", "chrome", "tyre", "saddle", "skin", "cloth", ...
    color: RGB  # sRGB in [0, 1]
    metallic: float = 0.0  # 0 matte .. 1 metal
    roughness: float = 0.5  # 0 mirror .. 1 diffuse
    pattern: int = 0  # index into PATTERNS (0 plain)
    color2: RGB = (0.0, 0.0, 0.0)  # the pattern's second colour, sRGB
    period: float = 0.05  # the pattern's period, metres in the mesh frame

    def __post_init__(self):
        for field in ("color", "color2"):
            c = getattr(self, field)
            if len(c) != 3 or not all(0.0 <= x <= 1.0 for x in c):
                raise ValueError(f"Material {self.name!r}: {field} must be 3 values in [0, 1], got {c}")
        if not 0 <= self.pattern < len(PATTERNS):
            raise ValueError(f"Material {self.name!r}: pattern must index {PATTERNS}, got {self.pattern}")
        if not self.period > 0:
            raise ValueError(f"Material {self.name!r}: period must be > 0 m, got {self.period}")
        for field, v in (("metallic", self.metallic), ("roughness", self.roughness)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"Material {self.name!r}: {field} must be in [0, 1], got {v}")

    @property
    def rgba8(self) -> tuple[int, int, int, int]:
        """The colour as 8-bit RGBA (opaque)."""
        r, g, b = (int(round(255 * c)) for c in self.color)
        return r, g, b, 255


def paint(color: RGB, *, gloss: float = 0.6) -> Material:
    """Frame paint of a colour; gloss 0 (matte) .. 1 (lacquer)."""
    return Material("paint", tuple(float(c) for c in color), metallic=0.1, roughness=1.0 - 0.8 * gloss)


# Shared finishes (bicycle parts).
CHROME = Material("chrome", (0.80, 0.81, 0.83), metallic=1.0, roughness=0.15)
ALUMINIUM = Material("aluminium", (0.70, 0.71, 0.73), metallic=0.9, roughness=0.35)
BLACK_METAL = Material("black_metal", (0.10, 0.10, 0.11), metallic=0.6, roughness=0.45)
CHAIN = Material("chain", (0.33, 0.32, 0.30), metallic=0.9, roughness=0.5)
TYRE_BLACK = Material("tyre", (0.07, 0.07, 0.07), metallic=0.0, roughness=0.9)
TYRE_GUM = Material("tyre", (0.55, 0.38, 0.20), metallic=0.0, roughness=0.85)  # tan wall
TYRE_WHITE = Material("tyre", (0.88, 0.87, 0.84), metallic=0.0, roughness=0.85)  # whitewall cruiser
RUBBER = Material("rubber", (0.12, 0.12, 0.12), metallic=0.0, roughness=0.9)  # grips, pedals
SADDLE_BLACK = Material("saddle", (0.09, 0.09, 0.10), metallic=0.0, roughness=0.6)
SADDLE_BROWN = Material("saddle", (0.42, 0.24, 0.12), metallic=0.0, roughness=0.55)
SADDLE_WHITE = Material("saddle", (0.92, 0.92, 0.90), metallic=0.0, roughness=0.5)

# Paint colours the catalogue draws from (sRGB).
PAINT_COLOURS: dict[str, RGB] = {
    "red": (0.78, 0.10, 0.10),
    "racing_green": (0.05, 0.32, 0.18),
    "sky_blue": (0.35, 0.62, 0.88),
    "navy": (0.09, 0.15, 0.38),
    "orange": (0.95, 0.48, 0.08),
    "yellow": (0.95, 0.82, 0.12),
    "white": (0.93, 0.93, 0.92),
    "black": (0.08, 0.08, 0.09),
    "silver": (0.72, 0.73, 0.75),
    "mint": (0.55, 0.85, 0.72),
    "purple": (0.45, 0.20, 0.60),
    "pink": (0.95, 0.52, 0.70),
    "teal": (0.05, 0.52, 0.55),
    "lime": (0.60, 0.85, 0.15),
    "cream": (0.93, 0.88, 0.74),
    "burgundy": (0.45, 0.06, 0.14),
    "olive": (0.40, 0.42, 0.18),
    "copper": (0.72, 0.42, 0.25),
}
