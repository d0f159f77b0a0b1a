"""Counting hits over thresholds, separate from the error functions (after Objectron's `HitMiss`).

A sample without a prediction is a miss at every threshold (`add_misses`), so recalls and ARs are
over all ground-truth samples, never only over the predicted ones.
"""

from __future__ import annotations

import numpy as np


class HitMiss:
    """Percent of values strictly below (or above) each named threshold.

    >>> acc = HitMiss({"px5": 5.0, "px10": 10.0}, below=True)
    >>> acc.add([3.0, 7.0]); acc.add_misses(2)
    >>> acc.percent()
    {'px5': 25.0, 'px10': 50.0}
    """

    def __init__(self, thresholds: dict[str, float], below: bool = True):
        self.thresholds = dict(thresholds)
        self.below = below
        self.hits = {k: 0 for k in self.thresholds}
        self.total = 0

    def add(self, values) -> None:
        """Count values (any shape); NaN and inf never hit a `below` threshold."""
        v = np.asarray(values, float).ravel()
        for k, t in self.thresholds.items():
            self.hits[k] += int(np.sum(v < t) if self.below else np.sum(v > t))
        self.total += v.size

    def add_misses(self, count: int) -> None:
        """Count `count` failures at every threshold (missing predictions)."""
        self.total += int(count)

    def percent(self) -> dict[str, float | None]:
        """{name: percent in [0, 100]}; None when nothing was counted."""
        return {k: (100.0 * h / self.total if self.total else None) for k, h in self.hits.items()}


class JointHitMiss:
    """Percent of samples whose two errors are both strictly below a pair of thresholds (rotation, distance).

    >>> acc = JointHitMiss({"10deg10cm": (10.0, 0.10)})
    >>> acc.add([5.0, 5.0], [0.05, 0.2]); acc.percent()
    {'10deg10cm': 50.0}
    """

    def __init__(self, thresholds: dict[str, tuple[float, float]]):
        self.thresholds = dict(thresholds)
        self.hits = {k: 0 for k in self.thresholds}
        self.total = 0

    def add(self, a, b) -> None:
        a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
        for k, (ta, tb) in self.thresholds.items():
            self.hits[k] += int(np.sum((a < ta) & (b < tb)))
        self.total += a.size

    def add_misses(self, count: int) -> None:
        self.total += int(count)

    def percent(self) -> dict[str, float | None]:
        return {k: (100.0 * h / self.total if self.total else None) for k, h in self.hits.items()}


def mean_or_none(values) -> float | None:
    """Mean of a non-empty sequence, else None (written as null, never a silent 0)."""
    v = np.asarray(values, float)
    return float(v.mean()) if v.size else None
