"""The bicycle catalogue: 23 named bicycles drawn from per-type geometry ranges with fixed seeds,
any number of random ones, and the `bike8d bikes` / `bike8d keypoints` reports.

Each type's ranges (`TYPE_RANGES`) are typical production geometry for that type (metres, degrees):
a catalogue entry is `sample_params(kind, seed, name)`, so the same seed always gives the same bicycle.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import numpy as np

from bike8d.assets.bicycle import Bicycle, BicycleParams, build_bicycle, outer_wheel_radius
from bike8d.assets.materials import PAINT_COLOURS
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import heading, repose
from bike8d.kinematics.pose import NUM_PARAMS, pose_from_dict

# Per type: field -> (low, high) uniform range, or a tuple of choices (picked uniformly), or a value.
# Entries keyed by wheel size (dict) depend on the drawn wheel. "fork_clearance" is added to the
# wheel radius to give fork_length (axle-to-crown).
TYPE_RANGES: dict[str, dict] = {
    "road": dict(wheel_in=(28.0,), tyre_width=(0.023, 0.032), wheelbase=(0.97, 1.01), chainstay=(0.405, 0.42),
                 head_angle=(72.0, 73.8), seat_angle=(72.5, 74.5), bb_drop=(0.066, 0.074),
                 fork_clearance=(0.035, 0.045), fork_offset=(0.043, 0.05), head_tube=(0.12, 0.19),
                 steerer_stack=(0.03, 0.06), top_tube_slope=(0.0, 8.0), saddle_height=(0.68, 0.79),
                 crank_length=(0.165, 0.175), pedal_spacing=(0.10, 0.11), stem_length=(0.09, 0.12),
                 stem_angle=(-10.0, 6.0), bar_shape=("drop",), bar_width=(0.38, 0.44),
                 frame_style=("diamond",), tube_radius=(0.015, 0.018), spokes=(20, 24, 28, 32),
                 chainring_teeth=(50, 52, 53), cog_teeth=(11, 12), cassette=True, fenders=False,
                 suspension=False, disc_brakes=(False, True)),
    "gravel": dict(wheel_in=(28.0,), tyre_width=(0.038, 0.045), wheelbase=(1.01, 1.05),
                   chainstay=(0.42, 0.435),
                   head_angle=(70.5, 72.0), seat_angle=(72.5, 74.0), bb_drop=(0.07, 0.08),
                   fork_clearance=(0.05, 0.06), fork_offset=(0.045, 0.05), head_tube=(0.13, 0.18),
                   steerer_stack=(0.03, 0.06), top_tube_slope=(4.0, 10.0), saddle_height=(0.68, 0.78),
                   crank_length=(0.165, 0.175), pedal_spacing=(0.10, 0.115), stem_length=(0.08, 0.1),
                   stem_angle=(-6.0, 6.0), bar_shape=("drop",), bar_width=(0.42, 0.48),
                   frame_style=("diamond",), tube_radius=(0.016, 0.019), spokes=(24, 28, 32),
                   chainring_teeth=(40, 42), cog_teeth=(10, 11), cassette=True, fenders=(False, True),
                   suspension=False, disc_brakes=True),
    "mountain": dict(wheel_in=(26.0, 27.5, 29.0), tyre_width=(0.055, 0.062), wheelbase=(1.12, 1.22),
                     chainstay=(0.425, 0.445), head_angle=(65.0, 68.0), seat_angle=(73.5, 76.0),
                     bb_drop=(0.03, 0.055), fork_clearance=(0.13, 0.16), fork_offset=(0.037, 0.051),
                     head_tube=(0.10, 0.13), steerer_stack=(0.02, 0.05), top_tube_slope=(8.0, 16.0),
                     saddle_height=(0.68, 0.78), crank_length=(0.170, 0.175), pedal_spacing=(0.11, 0.125),
                     stem_length=(0.04, 0.07), stem_angle=(-4.0, 8.0), bar_shape=("riser", "flat"),
                     bar_width=(0.74, 0.80), frame_style=("diamond",), tube_radius=(0.019, 0.023),
                     spokes=(28, 32), chainring_teeth=(30, 32, 34), cog_teeth=(10, 11), cassette=True,
                     fenders=False, suspension=True, disc_brakes=True),
    "city": dict(wheel_in=(28.0,), tyre_width=(0.035, 0.045), wheelbase=(1.06, 1.12), chainstay=(0.44, 0.47),
                 head_angle=(68.0, 70.0), seat_angle=(69.0, 72.0), bb_drop=(0.06, 0.075),
                 fork_clearance=(0.05, 0.06), fork_offset=(0.045, 0.055), head_tube=(0.16, 0.24),
                 steerer_stack=(0.06, 0.12), top_tube_slope=(0.0, 6.0), saddle_height=(0.68, 0.78),
                 crank_length=(0.165, 0.170), pedal_spacing=(0.10, 0.115), stem_length=(0.05, 0.08),
                 stem_angle=(10.0, 25.0), bar_shape=("cruiser", "riser", "cruiser"), bar_width=(0.56, 0.64),
                 frame_style=("step_through", "diamond", "step_through"), tube_radius=(0.016, 0.019),
                 spokes=(36,), chainring_teeth=(38, 40), cog_teeth=(18, 20), cassette=False, fenders=True,
                 suspension=False, disc_brakes=False),
    "hybrid": dict(wheel_in=(28.0,), tyre_width=(0.032, 0.042), wheelbase=(1.04, 1.08),
                   chainstay=(0.43, 0.45),
                   head_angle=(70.0, 72.0), seat_angle=(72.0, 74.0), bb_drop=(0.065, 0.075),
                   fork_clearance=(0.045, 0.055), fork_offset=(0.045, 0.05), head_tube=(0.13, 0.19),
                   steerer_stack=(0.03, 0.06), top_tube_slope=(3.0, 8.0), saddle_height=(0.68, 0.78),
                   crank_length=(0.170, 0.175), pedal_spacing=(0.105, 0.12), stem_length=(0.08, 0.10),
                   stem_angle=(6.0, 15.0), bar_shape=("flat", "riser"), bar_width=(0.60, 0.68),
                   frame_style=("diamond",), tube_radius=(0.017, 0.02), spokes=(32, 36),
                   chainring_teeth=(42, 44, 48), cog_teeth=(11, 12), cassette=True, fenders=(False, True),
                   suspension=False, disc_brakes=(False, True)),
    "bmx": dict(wheel_in=(20.0,), tyre_width=(0.05, 0.06), wheelbase=(0.94, 1.0), chainstay=(0.33, 0.36),
                head_angle=(74.0, 75.5), seat_angle=(70.0, 72.0), bb_drop=(-0.035, -0.02),
                fork_clearance=(0.025, 0.03), fork_offset=(0.025, 0.03), head_tube=(0.11, 0.13),
                steerer_stack=(0.03, 0.05), top_tube_slope=(0.0, 3.0), saddle_height=(0.45, 0.55),
                crank_length=(0.170, 0.180), pedal_spacing=(0.11, 0.12), stem_length=(0.045, 0.055),
                stem_angle=(0.0, 10.0), bar_shape=("bmx",), bar_width=(0.70, 0.76), frame_style=("diamond",),
                tube_radius=(0.018, 0.021), spokes=(36, 48), chainring_teeth=(25, 28), cog_teeth=(9,),
                cassette=False, fenders=False, suspension=False, disc_brakes=False),
    "kids": dict(wheel_in=(16.0, 20.0, 24.0), tyre_width=(0.04, 0.05),
                 wheelbase={16.0: (0.72, 0.80), 20.0: (0.85, 0.92), 24.0: (0.98, 1.04)},
                 chainstay={16.0: (0.29, 0.31), 20.0: (0.36, 0.38), 24.0: (0.40, 0.42)},
                 head_angle=(68.0, 71.0), seat_angle=(70.0, 73.0), bb_drop=(0.0, 0.02),
                 fork_clearance=(0.03, 0.04), fork_offset=(0.03, 0.04), head_tube=(0.09, 0.12),
                 steerer_stack=(0.04, 0.08), top_tube_slope=(5.0, 15.0),
                 saddle_height={16.0: (0.42, 0.48), 20.0: (0.52, 0.60), 24.0: (0.60, 0.68)},
                 crank_length={16.0: (0.10, 0.114), 20.0: (0.127, 0.14), 24.0: (0.145, 0.152)},
                 pedal_spacing=(0.085, 0.095), stem_length=(0.04, 0.06), stem_angle=(10.0, 20.0),
                 bar_shape=("riser", "flat"),
                 bar_width={16.0: (0.48, 0.54), 20.0: (0.52, 0.58), 24.0: (0.56, 0.62)},
                 frame_style=("step_through", "diamond"), tube_radius=(0.015, 0.018), spokes=(20, 24, 28),
                 chainring_teeth=(28, 32), cog_teeth=(16, 18), cassette=False, fenders=(False, True),
                 suspension=False, disc_brakes=False),
    "cruiser": dict(wheel_in=(26.0,), tyre_width=(0.055, 0.06), wheelbase=(1.12, 1.2), chainstay=(0.44, 0.48),
                    head_angle=(67.0, 69.0), seat_angle=(67.0, 70.0), bb_drop=(0.06, 0.08),
                    fork_clearance=(0.05, 0.06), fork_offset=(0.05, 0.06), head_tube=(0.15, 0.2),
                    steerer_stack=(0.06, 0.1), top_tube_slope=(0.0, 4.0), saddle_height=(0.66, 0.74),
                    crank_length=(0.165, 0.170), pedal_spacing=(0.11, 0.12), stem_length=(0.04, 0.06),
                    stem_angle=(5.0, 15.0), bar_shape=("cruiser",), bar_width=(0.60, 0.68),
                    frame_style=("cruiser",), tube_radius=(0.019, 0.022), spokes=(36,),
                    chainring_teeth=(36, 38), cog_teeth=(18, 20), cassette=False, fenders=True,
                    suspension=False, disc_brakes=False),
    "folding": dict(wheel_in=(16.0, 20.0), tyre_width=(0.035, 0.045),
                    wheelbase={16.0: (0.98, 1.04), 20.0: (1.0, 1.06)},
                    chainstay={16.0: (0.36, 0.40), 20.0: (0.38, 0.42)},
                    head_angle=(70.0, 73.0), seat_angle=(70.0, 73.0), bb_drop=(-0.06, -0.03),
                    fork_clearance=(0.03, 0.035), fork_offset=(0.03, 0.04), head_tube=(0.16, 0.22),
                    steerer_stack=(0.33, 0.42), top_tube_slope=(0.0, 0.0), saddle_height=(0.68, 0.78),
                    crank_length=(0.165, 0.170), pedal_spacing=(0.10, 0.11), stem_length=(0.01, 0.03),
                    stem_angle=(0.0, 0.0), bar_shape=("flat", "riser"), bar_width=(0.54, 0.60),
                    frame_style=("folding",), tube_radius=(0.02, 0.024), spokes=(16, 20, 28),
                    chainring_teeth=(44, 50, 52), cog_teeth=(12, 13), cassette=False, fenders=(False, True),
                    suspension=False, disc_brakes=False),
}

# The catalogue: (name, type, seed). Names are stable ids (`bike_id` in datasets).
CATALOGUE_SPEC: tuple[tuple[str, str, int], ...] = (
    ("road-1", "road", 101), ("road-2", "road", 102), ("road-3", "road", 103), ("road-4", "road", 104),
    ("gravel-1", "gravel", 151),
    ("mountain-1", "mountain", 201), ("mountain-2", "mountain", 202), ("mountain-3", "mountain", 203),
    ("mountain-4", "mountain", 204),
    ("city-1", "city", 301), ("city-2", "city", 302), ("city-3", "city", 303),
    ("hybrid-1", "hybrid", 401), ("hybrid-2", "hybrid", 402),
    ("bmx-1", "bmx", 501), ("bmx-2", "bmx", 502),
    ("kids-1", "kids", 601), ("kids-2", "kids", 602), ("kids-3", "kids", 603),
    ("cruiser-1", "cruiser", 701), ("cruiser-2", "cruiser", 702),
    ("folding-1", "folding", 801), ("folding-2", "folding", 802),
)
# Wheel sizes pinned where a type offers several, so the catalogue covers each size.
_PINNED_WHEEL = {"mountain-1": 29.0, "mountain-2": 27.5, "mountain-3": 26.0, "mountain-4": 29.0,
                 "kids-1": 16.0, "kids-2": 20.0, "kids-3": 24.0, "folding-1": 16.0, "folding-2": 20.0}
# Styles pinned so that the catalogue shows each frame and bar style its types allow.
_PINNED_STYLE = {"city-2": dict(frame_style="diamond", bar_shape="riser"),
                 "city-3": dict(bar_shape="flat"), "kids-1": dict(frame_style="step_through"),
                 "mountain-2": dict(bar_shape="riser"), "mountain-4": dict(bar_shape="riser")}

_RANDOM_RE = re.compile(r"^random-(\d+)$")


def _draw(rng: np.random.Generator, spec):
    if isinstance(spec, tuple) and len(spec) == 2 and all(isinstance(s, float) for s in spec):
        return float(rng.uniform(*spec))
    if isinstance(spec, tuple):
        return spec[int(rng.integers(len(spec)))]
    return spec


def sample_params(kind: str, seed: int, name: str, wheel_in: float | None = None) -> BicycleParams:
    """Draw one bicycle of type `kind` from TYPE_RANGES with a seeded generator (reproducible)."""
    if kind not in TYPE_RANGES:
        raise Bike8dError(f"unknown bicycle type {kind!r}; expected one of {sorted(TYPE_RANGES)}")
    rng = np.random.default_rng(seed)
    spec = TYPE_RANGES[kind]
    wheel = spec["wheel_in"][int(rng.integers(len(spec["wheel_in"])))]  # always a choice of sizes
    wheel = float(wheel if wheel_in is None else wheel_in)
    out: dict = {}
    for key, s in spec.items():
        if key == "wheel_in":
            continue
        out[key] = _draw(rng, s[wheel] if isinstance(s, dict) else s)
    colours = list(PAINT_COLOURS)
    frame, accent = rng.choice(len(colours), size=2, replace=False)
    kw = dict(
        wheel_in=wheel,
        frame_color=PAINT_COLOURS[colours[frame]],
        accent_color=PAINT_COLOURS[colours[accent]],
        rim_finish=("silver", "black")[int(rng.integers(2))],
        tyre_wall=("black", "black", "gum", "white")[int(rng.integers(4))] if kind in ("city", "cruiser")
        else ("black", "black", "gum")[int(rng.integers(3))],
        saddle_color=("black", "brown", "white")[int(rng.integers(3))],
    )
    fork_clearance = out.pop("fork_clearance")
    out.update(kw)
    out["fork_length"] = outer_wheel_radius(wheel, out["tyre_width"]) + fork_clearance
    for k in ("spokes", "chainring_teeth", "cog_teeth"):
        out[k] = int(out[k])
    return BicycleParams(name=name, kind=kind, seed=seed, **out)


CATALOGUE: tuple[BicycleParams, ...] = tuple(
    dataclasses.replace(sample_params(kind, seed, name, _PINNED_WHEEL.get(name)),
                        **_PINNED_STYLE.get(name, {}))
    for name, kind, seed in CATALOGUE_SPEC
)
NAMES: tuple[str, ...] = tuple(p.name for p in CATALOGUE)


@functools.cache
def _catalogue_bicycle(index: int) -> Bicycle:
    return build_bicycle(CATALOGUE[index])


@functools.lru_cache(maxsize=64)
def random_bicycle(seed: int) -> Bicycle:
    """A random bicycle (any type, any geometry in the type's ranges) named "random-<seed>"; cached."""
    seed = int(seed)
    rng = np.random.default_rng([seed, 0xB1CE])
    kind = sorted(TYPE_RANGES)[int(rng.integers(len(TYPE_RANGES)))]
    return build_bicycle(sample_params(kind, int(rng.integers(2**31)), f"random-{seed}"))


def _unknown(bike) -> Bike8dError:
    return Bike8dError(f"unknown bicycle {bike!r}; expected an index 0..{len(CATALOGUE) - 1}, "
                       f"'random-<seed>', or one of: {', '.join(NAMES)}")


def get_bicycle(bike: int | str) -> Bicycle:
    """Catalogue bicycle by index (0..22, int or digit string) or name ("road-1", "random-7"); cached."""
    if isinstance(bike, Bicycle):
        return bike
    if isinstance(bike, (int, np.integer)) and not isinstance(bike, bool):
        if 0 <= int(bike) < len(CATALOGUE):
            return _catalogue_bicycle(int(bike))
        raise _unknown(bike)
    if isinstance(bike, str):
        s = bike.strip()
        if s.isdigit():
            return get_bicycle(int(s))
        if s in NAMES:
            return _catalogue_bicycle(NAMES.index(s))
        m = _RANDOM_RE.match(s)
        if m:
            return random_bicycle(int(m.group(1)))
    raise _unknown(bike)


def format_catalogue() -> str:
    """The catalogue as a text table with key dimensions (`bike8d bikes`)."""
    head = (f"{'#':>2} {'name':<11} {'type':<8} {'wheel':>5} {'tyre':>4} {'wbase':>5} {'head':>5} "
            f"{'seat':>5} {'bbdrop':>6} {'crank':>5} {'saddle':>6} {'bars':<7} {'width':>5} "
            f"{'frame':<12} {'tris':>6}")
    units = (f"{'':>2} {'':<11} {'':<8} {'in':>5} {'mm':>4} {'m':>5} {'deg':>5} {'deg':>5} {'mm':>6} "
             f"{'mm':>5} {'m':>6} {'':<7} {'m':>5} {'':<12} {'':>6}")
    rows = [head, units]
    for i, p in enumerate(CATALOGUE):
        b = get_bicycle(i)
        rows.append(f"{i:>2} {p.name:<11} {p.kind:<8} {p.wheel_in:>5g} {p.tyre_width * 1000:>4.0f} "
                    f"{p.wheelbase:>5.3f} {p.head_angle:>5.1f} {p.seat_angle:>5.1f} {p.bb_drop * 1000:>6.0f} "
                    f"{p.crank_length * 1000:>5.0f} {p.saddle_height:>6.3f} {p.bar_shape:<7} "
                    f"{p.bar_width:>5.2f} {p.frame_style:<12} {b.num_triangles:>6}")
    rows.append("wheel: nominal size; saddle: BB centre to saddle top along the seat tube; "
                "also 'random-<seed>' for random bicycles")
    return "\n".join(rows)


def keypoints_report(bike, pose) -> dict:
    """Canonical and posed keypoints, heading and canonical 3D box of a bicycle for a pose (8,) or dict.

    Returns {"canonical": 11x3 (body frame), "posed": 11x3 (world), "heading": [3] (world unit
    vector), "box3d_canonical": {"min": [3], "max": [3]}} as plain lists, metres.
    """
    b = get_bicycle(bike)
    if isinstance(pose, dict):
        pose = pose_from_dict(pose, fill_missing=True)
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (NUM_PARAMS,):
        raise Bike8dError(f"pose: expected {NUM_PARAMS} values, got shape {pose.shape}")
    kc = np.asarray(b.keypoints, dtype=np.float64)
    return {
        "canonical": kc.tolist(),
        "posed": repose(kc, pose).tolist(),
        "heading": heading(kc, pose).tolist(),
        "box3d_canonical": {"min": list(b.box3d_canonical["min"]), "max": list(b.box3d_canonical["max"])},
    }
