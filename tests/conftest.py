"""Fixtures for every test."""

import pytest


@pytest.fixture(autouse=True)
def no_default_detector(monkeypatch):
    """No test sees a detector or rider model that scripts/get_detector.py built for this machine's user:
    `predict` and `serve` fall back on the detector when given no boxes (photos.detector.default_detector)
    and use the rider model where it is (photos.rider.default_rider_pose). (No tmp_path: this runs for
    every test.)"""
    monkeypatch.delenv("BIKE8D_DETECTOR", raising=False)
    monkeypatch.setattr("bike8d.photos.detector.DEFAULT_DETECTOR", "/nonexistent/bike8d/no-detector.onnx")
    monkeypatch.delenv("BIKE8D_RIDER_POSE", raising=False)
    monkeypatch.setattr("bike8d.photos.rider.DEFAULT_RIDER_POSE", "/nonexistent/bike8d/no-rider.onnx")
