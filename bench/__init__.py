"""Benchmarks, each a command: ``python -m bench.<name>`` (latency, accuracy and fidelity, temporal, tracking,
robot following, ROS 2 latency, soak).

Layout: every module directly in ``bench/`` is a command; what the commands share lives in packages:
``bench.worlds`` (the generated inputs with their ground truth: tracking scenes, heading clips, the robot-
following world), ``bench.tracking`` (tracker peers, boxmot's trackers in their own environment, the scores),
``bench.ros2`` (the live node and a client to drive it) and ``bench.latency`` (a command that is a package).
Results and how to reproduce them: bench/README.md.
"""
