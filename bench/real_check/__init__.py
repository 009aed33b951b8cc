"""A label-free accuracy check on real footage: ``python -m bench.real_check --video V --boxes B --model M.onnx``.

Per person-frame, the model's raw (``deg_continuous``) and smoothed (``smoothed_deg``) headings from the
runtime's own pipeline (``runtime.pipeline.Pipeline``: the person source, the tracker, the crops, the heading
filter) are compared with two references that need no labels:

- the walking direction of steady walkers (``walking.py``): from ground positions where the camera geometry is
  known, from the image motion of the box's foot point otherwise;
- BlazePose's torso direction (``pose.py``), run in its own environment (``pose_worker.py``).

Files: collect.py (the pass over the footage), walking.py, pose.py, pose_worker.py, report.py (figures, table,
plot), __main__.py (the command). What the figures mean and how to read them: docs/real_check.md.
"""
