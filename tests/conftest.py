"""Fixtures for every test."""

import pytest


@pytest.fixture(autouse=True)
def no_default_detector(monkeypatch):
    """No test sees a detector that scripts/get_detector.py built for this machine's user: `predict` and
    `serve` fall back on it when given no boxes (photos.detector.default_detector). (No tmp_path: this
    runs for every test.)"""
    monkeypatch.delenv("BIKE8D_DETECTOR", raising=False)
    monkeypatch.setattr("bike8d.photos.detector.DEFAULT_DETECTOR", "/nonexistent/bike8d/no-detector.onnx")
