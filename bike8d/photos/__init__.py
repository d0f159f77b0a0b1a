"""Photo in, pose out: reading photos, their cameras and boxes (given, from a detections file or an ONNX
detector), drawing the result, and the `bike8d predict` command. Builds on predictor.Predictor; never
imports data, render or train."""
