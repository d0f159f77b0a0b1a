"""bike8d: 8D pose of articulated bicycles and cyclists from one RGB image.

The conventions (frames, Euler order, camera, keypoint order, crop, file formats, metrics)
are those of SPEC.md; `bike8d.kinematics` and `bike8d.geometry` state each one once.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    """`bike8d.Predictor`, imported on first use (the command line stays light without it)."""
    if name == "Predictor":
        from bike8d.predictor import Predictor

        return Predictor
    raise AttributeError(f"module 'bike8d' has no attribute {name!r}")
