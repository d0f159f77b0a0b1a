"""SPEC §7 metrics: one pure function per error (pose_error), accumulators over thresholds (accumulate),
matching (matching), the protocol (protocol.evaluate / compute_metrics); `bike8d eval` is
`bike8d.metrics.evaluate_files.evaluate_files`."""

from bike8d.metrics.protocol import Evaluation, compute_metrics, evaluate

__all__ = ["Evaluation", "compute_metrics", "evaluate"]
