"""Named test-time fit settings for photographs (`bike8d predict --fit-profile`): which model.fit_* fields a
profile overrides, and the field of view it gives photos that come with no camera of their own.

- "model": the checkpoint's own model.fit_* and, for a photo without intrinsics, EXIF or --fov, the SPEC
  camera scaled to the photo (SPEC §1) -- what every earlier release did.
- "photo": the network's rotation and articulation kept (prior sigmas of 0.5°), the translation fitted to
  Dec_2DK's keypoints from a depth re-read from their spread (model.fit_depth keypoints), its lateral
  place free to 0.15 m of the network's (on photos the forward's t_x, t_y are the weaker ones), through
  the photo's own square-pixel intrinsics (model.fit_camera photo), the SPEC camera's horizontal field of
  view where the photo has none. Chosen on the real dev set's tuning photos and measured once on its
  held-out part (docs/results.md, "The photo fit" and "The photo fit's lateral prior"); worse on renders,
  where the fit's rotation and the network's depth are the better ones, so `bike8d evaluate` keeps the
  checkpoint's.
- "auto" (`predict`'s and `serve`'s default): "photo" for a fixed-camera model, "model" for a camera-aware
  one, whose photos come with their own calibrated camera and on which "photo" was never measured
  (`resolve_profile`; docs/results.md, "The photo fit as predict's default").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import DEFAULT_K, DEFAULT_SIZE
from bike8d.model.config import update

SPEC_FOV_DEG = math.degrees(2 * math.atan(DEFAULT_SIZE / 2 / DEFAULT_K[0, 0]))  # 35.49°


@dataclass(frozen=True)
class FitProfile:
    overrides: dict = field(default_factory=dict)  # model.fit_* field -> value
    fov: float | None = None  # horizontal field of view (deg) of photos with no camera; None: SPEC-scaled


PROFILES = {
    "model": FitProfile(),
    "photo": FitProfile(
        overrides={"fit_camera": "photo", "fit_depth": "keypoints",
                   "fit_pose_prior": [30.0, 0.5, 0.5, 0.5, 0.5, 0.15, 0.15, 0.5]},
        fov=SPEC_FOV_DEG,
    ),
}


AUTO = "auto"
CHOICES = (AUTO, *PROFILES)  # what `predict --fit-profile` and `serve --fit-profile` accept


def resolve_profile(name: str, model_cfg) -> str:
    """The profile a model reads photos with: AUTO gives "photo" for a fixed-camera model and "model"
    for a camera-aware one (model.camera_aware); any other name is checked and returned as it is."""
    if name == AUTO:
        return "model" if model_cfg.camera_aware else "photo"
    fit_profile(name)
    return name


def fit_profile(name: str) -> FitProfile:
    if name not in PROFILES:
        raise Bike8dError(f"--fit-profile: unknown profile {name!r}; known: {sorted(PROFILES)}")
    return PROFILES[name]


def with_profile(model_cfg, profile: FitProfile):
    """A model's config with the profile's model.fit_* overrides (a new config, checked and coerced as any
    config override is: model.config.update; the weights are untouched)."""
    return update(model_cfg, profile.overrides, "fit profile")
