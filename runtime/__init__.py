"""Part-HOE edge runtime: onnxruntime only, never torch.

Pipeline of one frame (each stage in the module named for it):
frames (video.py) -> detections (detector.py / boxes.py) -> tracks (tracker.py) -> crops (crop.py)
-> HOE (estimator.py) -> temporal filter (temporal.py) -> outputs (video.py, draw.py).
pipeline.py composes the stages; cli.py is the `hoe-infer` command.
"""
